"""Generated and compiled code: the C compiler (:mod:`.compiler`), the private, verified cache of
compiled libraries (:mod:`.cache`), and compiled step loops (:mod:`.steploop`)."""

from .cache import cache_dir, compiler_available, load_library
from .compiler import compile_timeout, find_c_compiler
from .steploop import StepLoop

__all__ = ["StepLoop", "load_library", "cache_dir", "compiler_available", "find_c_compiler", "compile_timeout"]
