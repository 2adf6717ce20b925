"""Plant files: your own plant as a Python module, for the command line and experiment files.

A plant file is a Python module (``plant.py``) that defines

* ``system()``: the plant, a :class:`~swingup.models.System` (required);
* ``problem()`` or ``problem(system)``: its transition, a
  :class:`~swingup.trajectory.TransitionProblem` (optional for a cart pendulum, whose default is the
  paper's swing-up, :func:`~swingup.trajectory.paper_problem`; required otherwise);
* ``Q``, ``R``: the LQR weights (optional; default ``Q`` 10 on every angle and position, 1 on every
  other state, ``R`` the identity);
* ``t_end`` (s, default the horizon plus 2 s) and ``n_intervals`` (the collocation mesh, default one
  interval per 20 ms) (optional).

``swingup run --plant-file plant.py`` (also ``tune``, ``robust`` and ``export``) or ``[plant] file =
"plant.py"`` in an experiment file (a path relative to the experiment file's folder, without
``..``) designs it; the other sections of the file (``[problem] T``, ``[lqr]``, ``[simulation]``,
``[plant]``/``[sensors]``, ...) override what the module gives.

**A plant file is code.** Loading it runs it, with your rights, so it is loaded only when you name
it: on the command line or in an experiment file you run (``SECURITY.md``). A design file made from
it records its name and SHA-256 (:func:`swingup.io.tables.plant_record`), never its code: the plant
of such a design is rebuilt only from the plant file you pass again, and only when its hash is the
recorded one. The bytes that were hashed are the bytes that run.

Examples
--------
>>> from pathlib import Path
>>> import swingup, tempfile
>>> src = Path(swingup.__file__).parents[2] / "examples" / "acrobot.py"
>>> pf = load_plant_file(src)
>>> pf.system.name, pf.case().problem.T
('acrobot', 4.0)
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import os
import sys
import types
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, SwingupError

_log = logging.getLogger(__name__)

MAX_PLANT_FILE_BYTES = 4 * 1024**2
"""The largest plant file read (bytes)."""


@dataclass(frozen=True, eq=False)
class PlantFile:
    """A loaded plant file (see the module notes).

    Attributes
    ----------
    path : Path
    sha256 : str
        Of the bytes that ran.
    system : System
        ``system()``, marked with its source (``info["plant_file"]``: the file's name and hash).
    module : types.ModuleType
        The module (its other definitions).
    """

    path: Path
    sha256: str
    system: Any
    module: types.ModuleType = field(repr=False)

    def _optional(self, name: str) -> Any:
        return getattr(self.module, name, None)

    def problem(self, system: Any = None) -> Any:
        """The module's ``problem()`` (given ``system`` when it takes one), else the paper's swing-up
        for a cart pendulum.

        Raises
        ------
        ConfigError
            No ``problem()`` for a plant that is not a cart pendulum, or one that returns no
            :class:`~swingup.trajectory.TransitionProblem`.
        """
        from ..models.families.cart_pendulum import is_cart_pendulum
        from ..trajectory import TransitionProblem, paper_problem

        sys_ = self.system if system is None else system
        make = self._optional("problem")
        if make is None:
            if is_cart_pendulum(sys_):
                return paper_problem(sys_)
            raise ConfigError(
                f"{self.path.name} defines no problem(): define problem() returning a TransitionProblem "
                "(start and end states, horizon T, bounds) for a plant that is not a cart pendulum"
            )
        try:
            takes = len(inspect.signature(make).parameters)
        except (TypeError, ValueError):
            takes = 0
        prob = self._call(make, "problem", sys_) if takes else self._call(make, "problem")
        if not isinstance(prob, TransitionProblem):
            raise ConfigError(f"{self.path.name}: problem() must return a TransitionProblem, got {type(prob).__name__}")
        if prob.system is not sys_ and tuple(prob.system.state_names) == tuple(sys_.state_names):
            prob = prob.replace(system=sys_)
        return prob

    def _call(self, fn: Any, what: str, *args: Any) -> Any:
        try:
            return fn(*args)
        except SwingupError:
            raise
        except Exception as exc:  # noqa: BLE001 - the user's code: say where it failed, in one line
            raise ConfigError(f"{self.path.name}: {what}() failed: {type(exc).__name__}: {exc}") from exc

    def weights(self, system: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)``: the module's, else the defaults (module notes)."""
        Q, R = self._optional("Q"), self._optional("R")
        if Q is None:
            Q = np.diag([10.0 if st.kind in ("angle", "position") else 1.0 for st in system.states])
        if R is None:
            R = np.eye(system.n_inputs)
        Qa, Ra = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
        if Qa.ndim == 1:
            Qa = np.diag(Qa)
        if Ra.ndim <= 1:
            Ra = np.diag(np.atleast_1d(Ra))
        return Qa, Ra

    def case(self, name: str | None = None) -> Any:
        """The :class:`~swingup.pipeline.Case` of the plant file: ``problem()``, ``Q``, ``R``, ``t_end``
        and ``n_intervals`` (module notes), solved with retries and refinement.

        Raises
        ------
        ConfigError
            For a problem, weights or options that do not fit the plant.
        """
        from ..pipeline import Case
        from ..trajectory import CollocationOptions
        from ..trajectory.retry import RetryOptions

        prob = self.problem()
        Q, R = self.weights(prob.system)
        t_end = self._optional("t_end")
        n_int = self._optional("n_intervals")
        try:
            return Case(
                name=name or _case_name(self.path),
                problem=prob,
                Q=Q,
                R=R,
                t_end=float(prob.T + 2.0 if t_end is None else t_end),
                collocation=CollocationOptions(n_intervals=int(n_int) if n_int is not None else max(2, int(round(prob.T / 0.02)))),
                robust=RetryOptions(),
            )
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{self.path.name}: {exc}") from None


def _case_name(path: Path) -> str:
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in path.stem)[:100]
    return stem or "plant"


def load_plant_file(path: str | os.PathLike[str], *, sha256: str | None = None) -> PlantFile:
    """Run a plant file and return its plant (module notes: a plant file is code).

    Parameters
    ----------
    path : path-like
        The ``.py`` file.
    sha256 : str, optional
        The hash the file must have (a design file's record); checked on the bytes before they run.

    Raises
    ------
    ConfigError
        The file is missing, not a ``.py`` file, too large, of another hash than ``sha256``, fails
        when it runs, or defines no ``system()`` returning a :class:`~swingup.models.System`.
    """
    from ..models.system import System

    p = Path(path)
    if p.suffix != ".py":
        raise ConfigError(f"a plant file is a Python module (plant.py), got {str(p)!r}")
    try:
        size = p.stat().st_size
        if not p.is_file():
            raise ConfigError(f"plant file {str(p)!r} is not a file")
        if size > MAX_PLANT_FILE_BYTES:
            raise ConfigError(f"plant file {str(p)!r} has {size} bytes, more than a plant file (at most {MAX_PLANT_FILE_BYTES // 1024**2} MiB)")
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"plant file {str(p)!r} not found") from None
    except OSError as exc:
        raise ConfigError(f"cannot read the plant file {str(p)!r}: {exc.strerror or exc}") from None
    digest = hashlib.sha256(data).hexdigest()
    if sha256 is not None and digest != sha256:
        raise ConfigError(
            f"plant file {str(p)!r} has the SHA-256 {digest[:12]}..., the design recorded {sha256[:12]}...: "
            "pass the plant file the design was made with"
        )
    name = f"swingup_plant_{_case_name(p)}_{digest[:12]}"
    module = types.ModuleType(name, f"plant file {p.name}")
    module.__file__ = str(p.resolve())
    _log.info("running the plant file %s (SHA-256 %s)", p, digest)
    sys.modules[name] = module  # for what needs its module while it runs (dataclasses, pickle by reference)
    try:
        exec(compile(data, str(p), "exec"), module.__dict__)  # noqa: S102 - a plant file is code the user named
    except SwingupError:
        raise
    except SyntaxError as exc:
        raise ConfigError(f"plant file {p.name}, line {exc.lineno}: {exc.msg}") from None
    except Exception as exc:  # noqa: BLE001 - the user's code: one line that says where
        raise ConfigError(f"plant file {p.name} failed when it ran: {type(exc).__name__}: {exc}") from exc
    make = getattr(module, "system", None)
    if not callable(make):
        raise ConfigError(f"plant file {p.name} defines no system(): define system() returning a swingup.models.System")
    pf0 = PlantFile(p, digest, None, module)
    system = pf0._call(make, "system")
    if not isinstance(system, System):
        raise ConfigError(f"plant file {p.name}: system() must return a swingup.models.System, got {type(system).__name__}")
    system = replace(system, info={**system.info, "plant_file": {"file": p.name, "sha256": digest}})
    return PlantFile(p, digest, system, module)
