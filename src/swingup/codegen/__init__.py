"""Generated and compiled code: the C compiler (:mod:`.compiler`), the private, verified cache of
compiled libraries (:mod:`.cache`), and compiled step loops (:mod:`.steploop`)."""

from .cache import cache_dir, compile_library, compiler_available, load_library
from .compiler import DEFAULT_COMPILE_TIMEOUT, compile_timeout, find_c_compiler, run_compiler
from .steploop import StepLoop

__all__ = [
    "StepLoop",
    "cache_dir",
    "compile_library",
    "compiler_available",
    "load_library",
    "DEFAULT_COMPILE_TIMEOUT",
    "compile_timeout",
    "find_c_compiler",
    "run_compiler",
]
