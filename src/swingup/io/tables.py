"""Export a design's tables to NPZ, CSV and MAT files, and load them back.

The tables of a :class:`~swingup.pipeline.Design` are what the rig needs: the reference and the gains
on the design grid (1 ms from 0 to ``T`` by default, the grid of ``design.gains``), the weights and the
model parameters. :func:`write_design` writes them in up to three formats:

``design.npz``
    Exactly these keys (:data:`NPZ_KEYS`):

    ============  ===========  =====================================================================
    key           shape        meaning
    ============  ===========  =====================================================================
    t             (N,)         uniform grid from 0 to the horizon ``T``
    x_ref         (N, n)       reference state
    u_ref         (N, m)       reference (feed-forward) input
    K             (N, m, n)    gains with the paper's sign: ``u = u_ref + K (x - x_ref)``
    S             (n, n)       terminal cost (the CARE solution at the end state)
    Q             (n, n)       state weight
    R             (m, m)       input weight
    state_names   (n,)         state names (unicode strings; identifiers, all different)
    input_names   (m,)         input names (unicode strings; identifiers, all different)
    params        ()           JSON string of the model parameters (``System.params_json()``); for the
                               cart-pendulum family ``{"g": .., "links": [{"L", "a", "m", "J", "d"}]}``
    ============  ===========  =====================================================================

    The arrays load with ``numpy.load(path)`` (no pickles); :func:`load_design` reads and checks them
    without it (see "Loading a file" below).
``design.csv``
    One row per grid point. Header: ``t``, the reference state by state name (``phi1, dphi1, x,
    dx``), the reference input by input name (``u``), then ``K_<input>_<state>`` for every gain entry
    (``K_u_phi1, ...``). Values are written with 17 significant digits (they read back exactly, with
    :func:`load_design_csv`).
``design.mat``
    The same keys as the NPZ file, written by :func:`scipy.io.savemat` (MATLAB ``load`` gives
    ``t`` as an N x 1 column, ``x_ref`` N x n, ``u_ref`` N x m, ``K`` N x m x n and the names as cell
    arrays), ready for Simulink ``From Workspace`` blocks, e.g. ``[t, x_ref]``.

What the states are
-------------------
The ``params`` JSON of a file written by :func:`write_design` holds the meaning of every state and
input, as the model declares it (:class:`~swingup.models.StateInfo`):
``"states": [{"name": "phi1", "kind": "angle", "unit": "rad", "label": "...", "rate_of": null,
"symbol": "\\varphi_{1}"}, ...]`` and ``"inputs": [{"name": "u", "unit": "m/s^2", "label": "...",
"symbol": "u", "accelerates": "dx"}]`` (``accelerates``: the rate state the input accelerates, or
``null``; files written before it was recorded have no such key). The 2-DOF controller wraps the
error of the ``angle`` states to (-pi, pi]; the C header, figures and reports label every state with
its unit. :attr:`DesignTables.states` gives them back.

Files written before the states were recorded (format 1) are read as they were written: an
``"angle_states"`` entry (a list of state names) lists the angles; without it the angles are the
states whose name starts with ``phi`` or ``theta`` (case-insensitive), the rule of that format
(:func:`angle_mask_from`). The other states of such a file are of kind ``other``, with no unit.

The design's limits
-------------------
The ``params`` JSON of a file written by :func:`write_design` from a design with bounds holds them:
``"bounds": {"u_min": [-25.0], "u_max": [25.0], "track": 0.52}``, the input bounds of the transition
problem (one finite number per input; left out when the problem has none, or an infinite one) and
the half-length of the physical track (m; left out without one). :attr:`DesignTables.bounds` gives
them back (:class:`DesignBounds`); ``swingup realtime`` clips its commands to them and stops at the
track's end, and ``swingup export --c`` saturates the C command to them, by default. Files without
the entry carry no limits: the commands of such a file are clipped only when asked to.

The ``params`` JSON is data: an object whose keys are identifiers and whose values are finite
numbers, except the reserved keys ``"links"`` (a non-empty list of objects with exactly the finite
numbers ``L, a, m, J, d``), ``"states"`` and ``"inputs"`` (above; units, labels and symbols are
printable text of at most 200 characters), ``"bounds"`` (above: ``u_min`` and ``u_max`` together,
lists of finite numbers with ``u_min <= u_max``, and a finite ``track > 0``), ``"angle_states"`` (a
list of state names) and ``"actuator"`` (``"speed_loop"``, with a number ``"tau"``). Anything else is
refused.

Loading a file
--------------
A design file is data, never code. :func:`load_design` (``.npz`` or ``.mat``) and
:func:`load_design_csv` (``.csv``) refuse, with a one-line :class:`~swingup.errors.DesignFileError`
that names the file and what is wrong:

* a file that is empty, truncated, corrupt or of another kind (the NPZ file is opened as a zip
  archive and every member's ``.npy`` header is read first; no pickle is ever loaded);
* missing, repeated or unknown members; object, structured, integer or complex arrays (the tables
  are real floating-point arrays, the names and ``params`` unicode text);
* shapes that do not fit together: ``t (N,)``, ``x_ref (N, n)``, ``u_ref (N, m)``, ``K (N, m, n)``,
  ``S, Q (n, n)``, ``R (m, m)`` for ``n`` state and ``m`` input names (checked on the headers, before
  any data is read); a CSV row with another number of values than the header, or a value that is not
  a number;
* a time grid ``t`` that is not uniform and increasing (the message gives the first offending index),
  NaN or Inf anywhere, ``Q`` or ``S`` not symmetric positive semi-definite, ``R`` not positive definite;
* state or input names that are not identifiers (ASCII letters, digits and ``_``, not starting with a
  digit, at most 64 characters) or that repeat: the names are printed into generated C, LaTeX and HTML;
* a ``params`` entry outside the structure above.

Before allocating anything, the loader adds up the sizes the file declares (the ``.npy`` headers of
an NPZ archive, checked against its zip entries and against what deflate can expand; the variables
of a MAT file, compressed ones decompressed as a stream and counted; the rows and columns of a CSV
file) and refuses a file that needs more than ``max_bytes`` (default
:data:`DEFAULT_MAX_DESIGN_BYTES`, 1 GiB) with a :class:`~swingup.errors.ResourceLimitError` that gives
the estimate and the limit. Raise the limit for a file you trust: ``load_design(path,
max_bytes=4 * 2**30)``, or ``--max-design-bytes 4G`` on the command line.

Examples
--------
>>> import tempfile
>>> from swingup.pipeline import design
>>> from swingup.io import load_design, write_design
>>> files = write_design(design("paper"), tempfile.mkdtemp())
>>> sorted(files)
['csv', 'mat', 'npz']
>>> tables = load_design(files["npz"])
>>> tables.K.shape, tables.state_names
((2001, 1, 4), ('phi1', 'dphi1', 'x', 'dx'))
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import logging
import math
import os
import re
import struct
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.lib import format as npy_format

from .._util.checks import check_weights, uniform_step
from .._util.files import atomic_open
from .._util.names import check_identifier, check_identifiers
from .._util.outputs import ensure_dir, warn_if_unverified
from ..control.tables import TwoDofController
from ..errors import ConfigError, DesignFileError, ResourceLimitError, ShapeError, SwingupError
from ..models.system import InputInfo, StateInfo

_log = logging.getLogger(__name__)

NPZ_KEYS: tuple[str, ...] = ("t", "x_ref", "u_ref", "K", "S", "Q", "R", "state_names", "input_names", "params")
"""The keys of ``design.npz`` and ``design.mat`` (no others)."""

FORMATS: tuple[str, ...] = ("npz", "csv", "mat")
"""The formats :func:`write_design` can write."""

FILE_STEM = "design"
"""Files are written as ``<out_dir>/design.<format>``."""

DEFAULT_MAX_DESIGN_BYTES = 1 << 30
"""The most data (bytes, 1 GiB) a design file may declare before :func:`load_design` refuses it."""

_FORMAT1_ANGLE_NAME = re.compile(r"^(phi|theta)", re.IGNORECASE)  # files of format 1 only
_TEXT_MAX = 200
_STRING_KEYS = ("state_names", "input_names", "params")
_ARRAY_KEYS = ("t", "x_ref", "u_ref", "K", "S", "Q", "R")
_LINK_KEYS = ("L", "a", "m", "J", "d")
_ACTUATORS = ("speed_loop",)


def angle_mask_from(state_names: Sequence[str], params: Mapping[str, Any] | None = None) -> np.ndarray:
    """The angle states of a design file: the ``"states"`` of its ``params``, else (a file of format 1)
    its ``"angle_states"`` list, else that format's name rule (see the module notes).

    Parameters
    ----------
    state_names : sequence of str
    params : mapping, optional
        The decoded ``params`` JSON.

    Returns
    -------
    ndarray of bool, shape (n,)

    Raises
    ------
    ConfigError
        If ``"angle_states"`` is not a list of state names.

    Examples
    --------
    >>> angle_mask_from(["phi1", "dphi1", "x", "dx"]).tolist()
    [True, False, False, False]
    >>> angle_mask_from(["q1", "dq1"], {"angle_states": ["q1"]}).tolist()
    [True, False]
    """
    names = [str(s) for s in state_names]
    if params is not None and "states" in params:
        return np.array([st.kind == "angle" for st in _recorded_states(params["states"], names)], dtype=bool)
    listed = None if params is None else params.get("angle_states")
    if listed is None:  # format 1: the rule that format was written with
        return np.array([bool(_FORMAT1_ANGLE_NAME.match(s)) for s in names], dtype=bool)
    if not isinstance(listed, list) or not all(isinstance(s, str) for s in listed):
        raise ConfigError(f'params "angle_states" must be a list of state names, got {listed!r}')
    unknown = [s for s in listed if s not in names]
    if unknown:
        raise ConfigError(f'params "angle_states" lists unknown states {unknown}; valid names: {", ".join(names)}')
    return np.array([s in listed for s in names], dtype=bool)


def _expected_shapes(N: int, n: int, m: int) -> dict[str, tuple[int, ...]]:
    """The shapes of the arrays of a design with ``N`` grid points, ``n`` states and ``m`` inputs."""
    return {"t": (N,), "x_ref": (N, n), "u_ref": (N, m), "K": (N, m, n), "S": (n, n), "Q": (n, n), "R": (m, m)}


def _real_array(value: Any, key: str) -> np.ndarray:
    """``value`` as a float array; complex and non-numeric arrays are refused (never cast silently)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{key} is not a numeric array ({exc})") from None
    if arr.dtype.kind == "c":
        raise ShapeError(f"{key} is complex (dtype {arr.dtype}); a design holds real arrays")
    if arr.dtype.kind not in "fiu":
        raise ShapeError(f"{key} must be a real numeric array, got dtype {arr.dtype}")
    return arr.astype(float, copy=False)


def _shaped(value: Any, key: str, shape: tuple[int, ...], context: str) -> np.ndarray:
    arr = _real_array(value, key)
    if arr.shape != shape:
        raise ShapeError(f"{key} must have shape {shape} for {context}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{key} contains NaN or Inf")
    return arr


def _checked_schedule(
    t: Any, x_ref: Any, u_ref: Any, K: Any, state_names: Any, input_names: Any
) -> tuple[dict[str, Any], str]:
    """The checked grid, reference, gains and names of a design's tables (shared by both table types),
    and the sizes as words for the messages about the other arrays."""
    grid = _real_array(t, "t")
    uniform_step(grid)
    names = tuple(check_identifiers(state_names, "state name", error=ShapeError))
    inputs = tuple(check_identifiers(input_names, "input name", error=ShapeError))
    N, n, m = grid.size, len(names), len(inputs)
    if n == 0 or m == 0:
        raise ShapeError(f"a design needs at least one state and one input, got {n} state and {m} input names")
    context = f"N = {N} grid points, n = {n} states ({', '.join(names)}) and m = {m} inputs ({', '.join(inputs)})"
    shapes = _expected_shapes(N, n, m)
    values: dict[str, Any] = {"t": grid, "state_names": names, "input_names": inputs}
    for key, arr in (("x_ref", x_ref), ("u_ref", u_ref), ("K", K)):
        values[key] = _shaped(arr, key, shapes[key], context)
    return values, context


def _checked_mask(mask: Any, names: tuple[str, ...], params: Mapping[str, Any] | None) -> np.ndarray:
    """The angle mask: ``mask`` if given, else by the rule of :func:`angle_mask_from` (which always
    checks an ``"angle_states"`` entry of ``params``)."""
    inferred = angle_mask_from(names, params)
    out = inferred if mask is None else np.asarray(mask, dtype=bool).reshape(-1)
    if out.shape != (len(names),):
        raise ShapeError(f"angle_mask must have {len(names)} entries, got {out.shape}")
    return out


@dataclass(frozen=True)
class DesignBounds:
    """The limits a design file records (its ``params`` ``"bounds"``, module notes).

    Attributes
    ----------
    u_min, u_max : tuple of float, optional
        Bounds of each input (both or neither); ``u_min <= u_max``.
    track : float, optional
        Half-length of the physical track (m).
    """

    u_min: tuple[float, ...] | None = None
    u_max: tuple[float, ...] | None = None
    track: float | None = None

    @property
    def symmetric_u_max(self) -> tuple[float, ...] | None:
        """The bound ``|u_i| <= a_i`` inside ``[u_min, u_max]`` (:func:`symmetric_bound`), or ``None``."""
        if self.u_min is None or self.u_max is None:
            return None
        return symmetric_bound(self.u_min, self.u_max)

    def as_json(self) -> dict[str, Any]:
        """The ``"bounds"`` entry of ``params`` (only what is known)."""
        out: dict[str, Any] = {}
        if self.u_min is not None and self.u_max is not None:
            out["u_min"], out["u_max"] = list(self.u_min), list(self.u_max)
        if self.track is not None:
            out["track"] = self.track
        return out


def symmetric_bound(u_min: Any, u_max: Any) -> tuple[float, ...] | None:
    """``a_i = min(-u_min_i, u_max_i)``: the symmetric bound ``|u_i| <= a_i`` inside the bounds, or
    ``None`` unless every ``a_i`` is finite and > 0.

    Examples
    --------
    >>> symmetric_bound([-25.0], [20.0])
    (20.0,)
    >>> symmetric_bound([0.0], [20.0]) is None
    True
    """
    a = np.minimum(-np.asarray(u_min, dtype=float).reshape(-1), np.asarray(u_max, dtype=float).reshape(-1))
    if a.size == 0 or not np.all(np.isfinite(a) & (a > 0)):
        return None
    return tuple(float(v) for v in a)


class _Schedule:
    """Sizes and the controller of tables with ``t``, ``x_ref``, ``u_ref``, ``K`` and the names."""

    t: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return len(self.state_names)

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m``."""
        return len(self.input_names)

    @property
    def horizon(self) -> float:
        """The last grid time ``T``."""
        return float(self.t[-1])

    @property
    def dt(self) -> float:
        """Spacing of the grid."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    def controller(
        self, *, feedback: bool = True, u_min: object | None = None, u_max: object | None = None
    ) -> TwoDofController:
        """The 2-DOF controller of these tables (``feedback=False``: feed-forward only)."""
        return TwoDofController.from_schedule(self, feedback=feedback, u_min=u_min, u_max=u_max)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class DesignTables(_Schedule):
    """The exported tables of a design (what :func:`load_design` returns).

    Accepted by :class:`~swingup.control.TwoDofController` (through :meth:`controller`) and by
    :func:`swingup.io.c_controller.write_c_controller` directly (it reads ``t``, ``x_ref``, ``u_ref``,
    ``K``, ``angle_mask``, ``state_names`` and ``input_names``).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Uniform, increasing grid from 0 to ``T``.
    x_ref : ndarray, shape (N, n)
    u_ref : ndarray, shape (N, m)
    K : ndarray, shape (N, m, n)
        Gains: ``u = u_ref + K (x - x_ref)``.
    S, Q : ndarray, shape (n, n)
        Symmetric positive semi-definite.
    R : ndarray, shape (m, m)
        Symmetric positive definite.
    state_names : tuple of str
        Identifiers (``[A-Za-z_][A-Za-z0-9_]*``, at most 64 characters), all different.
    input_names : tuple of str
        Identifiers, all different.
    params : str
        JSON object of the model parameters (structure in the module notes).
    angle_mask : ndarray of bool, shape (n,)
        Angle states (errors wrapped to (-pi, pi]); ``None`` (the default) infers them from the names
        and ``params`` by the rule of :func:`angle_mask_from`.

    Raises
    ------
    ShapeError
        Arrays of the wrong shape, complex or non-numeric, NaN or Inf, a time grid that is not
        uniform and increasing, names that are not identifiers or repeat.
    WeightError
        ``Q`` or ``S`` not symmetric positive semi-definite, ``R`` not positive definite.
    ConfigError
        ``params`` that is not a JSON object of the documented structure.
    """

    t: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    K: np.ndarray
    S: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    params: str
    angle_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        values, context = _checked_schedule(self.t, self.x_ref, self.u_ref, self.K, self.state_names, self.input_names)
        N, n, m = values["t"].size, len(values["state_names"]), len(values["input_names"])
        shapes = _expected_shapes(N, n, m)
        for key in ("S", "Q", "R"):
            values[key] = _shaped(getattr(self, key), key, shapes[key], context)
        check_weights(values["Q"], values["R"], n, m)
        check_weights(values["S"], values["R"], n, m, q_name="S")
        if not isinstance(self.params, str):
            raise ShapeError(f"params must be a JSON string, got {type(self.params).__name__}")
        params = _decode_params(self.params)
        values["angle_mask"] = _checked_mask(self.angle_mask, values["state_names"], params)
        bounds_from(params, m)
        for key, v in values.items():
            object.__setattr__(self, key, v)

    @property
    def params_dict(self) -> dict[str, Any]:
        """The decoded ``params`` JSON object."""
        return _decode_params(self.params)

    @property
    def states(self) -> tuple[StateInfo, ...]:
        """What each state is (kind, unit, label, rate of), as recorded in the file (module notes)."""
        return states_from(self.state_names, self.params_dict, np.asarray(self.angle_mask, dtype=bool))

    @property
    def inputs(self) -> tuple[InputInfo, ...]:
        """Name, unit and label of each input, as recorded in the file."""
        return inputs_from(self.input_names, self.params_dict)

    @property
    def bounds(self) -> DesignBounds | None:
        """The design's input bounds and track, as recorded in the file (``None``: it records none)."""
        return bounds_from(self.params_dict, len(self.input_names))

    @property
    def plant_record(self) -> dict[str, Any] | None:
        """What the plant is, as recorded (module notes, "The plant"): ``{"name", "family"}`` or
        ``{"name", "file", "sha256"}``; ``None`` for a file that records none."""
        rec = self.params_dict.get("plant")
        return dict(rec) if rec is not None else None

    @property
    def sensors(self) -> Any:
        """The rig's sensors the design was run with (:class:`~swingup.simulation.apparatus.Sensors`:
        encoders, velocity estimator, delay), as recorded; ``None`` for a design made without them."""
        data = self.params_dict.get("sensors")
        if data is None:
            return None
        from ..simulation.apparatus import Sensors

        return Sensors(**data)

    @property
    def t_end(self) -> float:
        """The run length of the design's case (recorded), else the horizon plus 2 s."""
        run = self.params_dict.get("run")
        return float(run["t_end"]) if run is not None else self.horizon + 2.0

    def plant(self, plant_file: str | os.PathLike[str] | None = None) -> Any:
        """The design model, rebuilt from what the file records (module notes, "The plant").

        A plant of a registered family is rebuilt from its parameters; nothing in the file is run.
        A plant from a plant file is rebuilt only from ``plant_file``, which the caller names and
        whose SHA-256 must be the recorded one (the file is then run: it is code).

        Raises
        ------
        ConfigError
            The file records no plant, or a plant of no family built in Python, or one from a plant
            file that is not given or whose hash differs.
        DesignFileError
            The recorded parameters do not build a model with the file's states.
        """
        return plant_of(self, plant_file)

    def simulate(
        self,
        *,
        closed_loop: bool = True,
        plant_file: str | os.PathLike[str] | None = None,
        system: Any = None,
        x0: object | None = None,
        t_end: float | None = None,
    ) -> Any:
        """The design in the loop with its model (:func:`swingup.simulation.simulate`), as
        :meth:`swingup.pipeline.Design.simulate` runs it: the run length and the track as recorded.

        Parameters
        ----------
        closed_loop : bool
            ``False``: the feed-forward alone.
        plant_file : path-like, optional
            The plant file of a design made from one (:meth:`plant`).
        system : System, optional
            The plant to simulate instead of the rebuilt design model.
        x0 : array_like, optional
            Start state (default: the reference's).
        t_end : float, optional
            Run length (default :attr:`t_end`).
        """
        from ..simulation import SuccessCriteria, simulate

        plant = system if system is not None else self.plant(plant_file)
        b = self.bounds
        return simulate(
            plant, self.controller(feedback=closed_loop), x0=x0, t_end=self.t_end if t_end is None else t_end, dt=self.dt,
            criteria=SuccessCriteria(track=None if b is None else b.track),
        )

    # ------------------------------------------------------------------ files
    def arrays(self) -> dict[str, np.ndarray]:
        """The NPZ content: exactly the keys of :data:`NPZ_KEYS`."""
        return {
            "t": self.t,
            "x_ref": self.x_ref,
            "u_ref": self.u_ref,
            "K": self.K,
            "S": self.S,
            "Q": self.Q,
            "R": self.R,
            "state_names": np.array(self.state_names, dtype=str),
            "input_names": np.array(self.input_names, dtype=str),
            "params": np.array(self.params, dtype=str),
        }

    def csv_header(self) -> list[str]:
        """Column names of ``design.csv``."""
        return _csv_header(self.state_names, self.input_names)

    def csv_rows(self) -> np.ndarray:
        """The numbers of ``design.csv``, shape (N, 1 + n + m + m n), in the order of :meth:`csv_header`."""
        N = self.t.size
        return np.hstack([self.t[:, None], self.x_ref, self.u_ref, self.K.reshape(N, -1)])

    def write(self, out_dir: str | os.PathLike[str], *, formats: Iterable[str] = FORMATS) -> dict[str, Path]:
        """Write ``design.<format>`` files into ``out_dir``; see :func:`write_design`."""
        fmts = _check_formats(formats)
        out = ensure_dir(out_dir)
        written: dict[str, Path] = {}
        for fmt in fmts:
            path = out / f"{FILE_STEM}.{fmt}"
            _WRITERS[fmt](self, path)
            written[fmt] = path
        return written


@dataclass(frozen=True, eq=False)
class CsvTables(_Schedule):
    """The tables of a ``design.csv`` (what :func:`load_design_csv` returns).

    The reference and the gains on the design grid, without the weights and the model parameters
    (the CSV file does not hold them). Accepted by :func:`swingup.io.c_controller.write_c_controller` and
    :meth:`controller` like :class:`DesignTables`.

    Attributes
    ----------
    t : ndarray, shape (N,)
    x_ref : ndarray, shape (N, n)
    u_ref : ndarray, shape (N, m)
    K : ndarray, shape (N, m, n)
    state_names, input_names : tuple of str
        Identifiers, all different.
    angle_mask : ndarray of bool, shape (n,)
        ``None`` (the default): by the name rule of :func:`angle_mask_from`.

    Raises
    ------
    ShapeError
        As :class:`DesignTables`.
    """

    t: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    K: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    angle_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        values, _ = _checked_schedule(self.t, self.x_ref, self.u_ref, self.K, self.state_names, self.input_names)
        values["angle_mask"] = _checked_mask(self.angle_mask, values["state_names"], None)
        for key, v in values.items():
            object.__setattr__(self, key, v)


def _csv_header(state_names: Sequence[str], input_names: Sequence[str]) -> list[str]:
    cols = ["t", *state_names, *input_names]
    return cols + [f"K_{u}_{s}" for u in input_names for s in state_names]


# ---------------------------------------------------------------------------------------------- params
def _short(value: Any) -> str:
    if isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    return text if len(text) <= 60 else text[:60] + "..."


def _finite_number(value: Any, what: str) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ok:
        try:
            ok = math.isfinite(value)
        except OverflowError:
            ok = False
    if not ok:
        raise ConfigError(f"{what} must be a finite number, got {_short(value)}")


def _reject_constant(name: str) -> None:
    raise ConfigError(f"params holds {name}; every value must be a finite number")


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ConfigError(f"params has the key {_short(key)} twice; every key must appear once")
        out[key] = value
    return out


def _check_links(value: Any) -> None:
    if not isinstance(value, list) or not value:
        raise ConfigError(f'params "links" must be a non-empty list of links {{"L", "a", "m", "J", "d"}}, got {_short(value)}')
    for i, link in enumerate(value, start=1):
        if not isinstance(link, dict) or set(link) != set(_LINK_KEYS):
            raise ConfigError(f'params "links" entry {i} must be an object of exactly L, a, m, J and d, got {_short(link)}')
        for key in _LINK_KEYS:
            _finite_number(link[key], f'params "links" entry {i} {key!r}')


def _decode_params(text: str) -> dict[str, Any]:
    """Decode the ``params`` JSON and check its structure (see the module notes); raise ConfigError."""
    try:
        decoded = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_pairs)
    except RecursionError:
        raise ConfigError('params nests too deeply; it must be a JSON object of numbers such as {"g": 9.81}') from None
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"params is not valid JSON ({exc}); it must be a JSON object such as {{\"g\": 9.81}}") from None
    if not isinstance(decoded, dict):
        raise ConfigError(f"params must be a JSON object, got {type(decoded).__name__}")
    for key, value in decoded.items():
        check_identifier(key, "params key", error=ConfigError)
        if key == "links":
            _check_links(value)
        elif key == "actuator":
            if value not in _ACTUATORS:
                raise ConfigError(f'params "actuator" must be one of {", ".join(_ACTUATORS)}, got {_short(value)}')
        elif key == "states":
            _check_infos(value, "states", ("name", "kind", "unit", "label", "rate_of", "symbol"))
        elif key == "inputs":
            _check_infos(value, "inputs", ("name", "unit", "label", "symbol"), optional=("accelerates",))
        elif key == "bounds":
            _check_bounds(value)
        elif key == "plant":
            _check_plant(value)
        elif key == "run":
            _check_run(value)
        elif key == "sensors":
            _check_sensors(value)
        elif key != "angle_states":  # checked against the state names by angle_mask_from
            _finite_number(value, f"params {key!r}")
    if "states" in decoded and "angle_states" in decoded:
        raise ConfigError('params has both "states" and "angle_states"; the kinds of "states" say which states are angles')
    return decoded


_PLANT_KEYS = ("family", "name", "file", "sha256")
_SHA256 = re.compile(r"[0-9a-f]{64}")


def _check_plant(value: Any) -> None:
    """The structure of a ``"plant"`` entry of ``params``: what the plant is (module notes, "The plant")."""
    if not isinstance(value, dict) or not value or not set(value) <= set(_PLANT_KEYS):
        raise ConfigError(f'params "plant" must be an object of {", ".join(_PLANT_KEYS)}, got {_short(value)}')
    for key in ("name", "file"):
        v = value.get(key)
        if v is not None and (not isinstance(v, str) or not v or len(v) > _TEXT_MAX or not v.isprintable()):
            raise ConfigError(f'params "plant" {key!r} must be printable text of at most {_TEXT_MAX} characters, got {_short(v)}')
    if "family" in value:
        check_identifier(value["family"], 'params "plant" family', error=ConfigError)
    if ("file" in value) != ("sha256" in value):
        raise ConfigError(f'params "plant" gives a plant file by its name and SHA-256 together, got {_short(value)}')
    if "sha256" in value and not (isinstance(value["sha256"], str) and _SHA256.fullmatch(value["sha256"])):
        raise ConfigError(f'params "plant" sha256 must be 64 lower-case hexadecimal digits, got {_short(value["sha256"])}')


def _check_sensors(value: Any) -> None:
    """A ``"sensors"`` entry of ``params``: the rig's encoders and estimator (``Sensors.as_dict()``),
    numbers, ``null`` and the estimator's name; it must build the :class:`Sensors` it describes."""
    if not isinstance(value, dict) or not value:
        raise ConfigError(f'params "sensors" must be an object of the [sensors] keys, got {_short(value)}')
    for key, v in value.items():
        check_identifier(key, 'params "sensors" key', error=ConfigError)
        if v is None or (isinstance(v, str) and key == "velocity"):
            continue
        _finite_number(v, f'params "sensors" {key!r}')
    from ..simulation.apparatus import Sensors

    try:
        Sensors(**value)
    except (SwingupError, TypeError) as exc:
        raise ConfigError(f'params "sensors" do not describe sensors: {_one_line(exc)}') from None


def _check_run(value: Any) -> None:
    """The structure of a ``"run"`` entry of ``params``: ``{"t_end": seconds}``, the case's run length."""
    if not isinstance(value, dict) or set(value) != {"t_end"}:
        raise ConfigError(f'params "run" must be an object {{"t_end": seconds}}, got {_short(value)}')
    _finite_number(value["t_end"], 'params "run" t_end')
    if value["t_end"] <= 0:
        raise ConfigError(f'params "run" t_end must be > 0 s, got {_short(value["t_end"])}')


def _check_bounds(value: Any) -> None:
    """The structure of a ``"bounds"`` entry of ``params`` (the input count is checked by :func:`bounds_from`)."""
    shape = '{"u_min": [...], "u_max": [...], "track": ...}'
    if not isinstance(value, dict) or not value or not set(value) <= {"u_min", "u_max", "track"}:
        raise ConfigError(f'params "bounds" must be an object of u_min and u_max (together) and/or track, {shape}, got {_short(value)}')
    if ("u_min" in value) != ("u_max" in value):
        raise ConfigError(f'params "bounds" must give u_min and u_max together, got {_short(value)}')
    if "u_min" in value:
        for side in ("u_min", "u_max"):
            v = value[side]
            if not isinstance(v, list) or not v:
                raise ConfigError(f'params "bounds" {side} must be a non-empty list of numbers (one per input), got {_short(v)}')
            for i, e in enumerate(v, start=1):
                _finite_number(e, f'params "bounds" {side} entry {i}')
        lo, hi = value["u_min"], value["u_max"]
        if len(lo) != len(hi) or any(a > b for a, b in zip(lo, hi, strict=True)):
            raise ConfigError(f'params "bounds" needs u_min <= u_max for every input, got u_min = {_short(lo)}, u_max = {_short(hi)}')
    if "track" in value:
        _finite_number(value["track"], 'params "bounds" track')
        if value["track"] <= 0:
            raise ConfigError(f'params "bounds" track (the half-length of the track, m) must be > 0, got {_short(value["track"])}')


def bounds_from(params: Mapping[str, Any] | None, n_inputs: int) -> DesignBounds | None:
    """The :class:`DesignBounds` of a file's decoded ``params`` (``None`` without a ``"bounds"`` entry);
    the input bounds must have ``n_inputs`` entries."""
    if params is None or "bounds" not in params:
        return None
    b = params["bounds"]
    if "u_min" in b and len(b["u_min"]) != n_inputs:
        raise ConfigError(f'params "bounds" u_min and u_max have {len(b["u_min"])} entries, the tables have {n_inputs} inputs')
    lo = tuple(float(v) for v in b["u_min"]) if "u_min" in b else None
    hi = tuple(float(v) for v in b["u_max"]) if "u_max" in b else None
    return DesignBounds(lo, hi, float(b["track"]) if "track" in b else None)


def _check_infos(value: Any, key: str, fields: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    """The structure of a ``"states"`` or ``"inputs"`` entry of ``params`` (names checked later);
    ``optional`` keys may be left out."""
    if not isinstance(value, list):
        raise ConfigError(f'params "{key}" must be a list of objects with {", ".join(fields)}, got {_short(value)}')
    for i, item in enumerate(value, start=1):
        if not isinstance(item, dict) or not set(fields) <= set(item) <= set(fields) | set(optional):
            also = f" (and optionally {', '.join(optional)})" if optional else ""
            raise ConfigError(f'params "{key}" entry {i} must be an object of exactly {", ".join(fields)}{also}, got {_short(item)}')
        for f in (*fields, *(k for k in optional if k in item)):
            v = item[f]
            if f in ("rate_of", "accelerates") and v is None:
                continue
            if not isinstance(v, str) or len(v) > _TEXT_MAX or not v.isprintable():
                raise ConfigError(f'params "{key}" entry {i} {f!r} must be printable text of at most {_TEXT_MAX} characters, got {_short(v)}')


def _recorded_states(entries: Sequence[Mapping[str, Any]], names: Sequence[str]) -> tuple[StateInfo, ...]:
    """The :class:`StateInfo` of a file's ``"states"`` entry, which must name the file's states in order."""
    listed = [e["name"] for e in entries]
    if listed != list(names):
        raise ConfigError(f'params "states" names {listed}, the tables have the states {list(names)}')
    try:
        out = tuple(StateInfo(e["name"], e["kind"], e["unit"], e["label"], e["rate_of"], e["symbol"]) for e in entries)
    except ShapeError as exc:
        raise ConfigError(f'params "states": {exc}') from None
    for st in out:
        if st.rate_of is not None and st.rate_of not in names:
            raise ConfigError(f'params "states": {st.name!r} is the rate of {st.rate_of!r}, which is not a state')
    return out


def _recorded_inputs(entries: Sequence[Mapping[str, Any]], names: Sequence[str]) -> tuple[InputInfo, ...]:
    listed = [e["name"] for e in entries]
    if listed != list(names):
        raise ConfigError(f'params "inputs" names {listed}, the tables have the inputs {list(names)}')
    try:
        return tuple(InputInfo(e["name"], e["unit"], e["label"], e["symbol"], e.get("accelerates")) for e in entries)
    except ShapeError as exc:
        raise ConfigError(f'params "inputs": {exc}') from None


def states_from(state_names: Sequence[str], params: Mapping[str, Any] | None, angle_mask: np.ndarray) -> tuple[StateInfo, ...]:
    """What the states of a design file are: its ``"states"`` entry, or for a file of format 1 the
    angles of ``angle_mask`` and every other state of kind ``other`` (module notes)."""
    if params is not None and "states" in params:
        return _recorded_states(params["states"], state_names)
    return tuple(StateInfo(str(s), "angle" if a else "other") for s, a in zip(state_names, angle_mask, strict=True))


def inputs_from(input_names: Sequence[str], params: Mapping[str, Any] | None) -> tuple[InputInfo, ...]:
    """The inputs of a design file: its ``"inputs"`` entry, or the bare names (format 1)."""
    if params is not None and "inputs" in params:
        return _recorded_inputs(params["inputs"], input_names)
    return tuple(InputInfo(str(s)) for s in input_names)


def _check_formats(formats: Iterable[str]) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    out: list[str] = []
    for f in formats:
        key = str(f).lower().lstrip(".")
        if key not in FORMATS:
            raise ConfigError(f"unknown export format {f!r}; valid formats: {', '.join(FORMATS)}")
        if key not in out:
            out.append(key)
    return tuple(out)


def plant_record(system: Any) -> dict[str, Any]:
    """The ``"plant"`` entry of a design file for ``system`` (module notes, "The plant")."""
    from ..models.families import family_of

    rec: dict[str, Any] = {"name": str(system.name)}
    fam = family_of(system)
    if fam is not None:
        rec["family"] = fam.name
    source = system.info.get("plant_file")
    if isinstance(source, Mapping):
        rec["file"], rec["sha256"] = str(source["file"]), str(source["sha256"])
    return rec


_META_KEYS = ("states", "inputs", "bounds", "plant", "run", "sensors", "angle_states", "actuator")


def plant_of(tables: DesignTables, plant_file: str | os.PathLike[str] | None = None) -> Any:
    """The design model of a loaded design file (:meth:`DesignTables.plant`)."""
    from ..models.actuator import with_speed_loop
    from ..models.families import get_family

    params = tables.params_dict
    rec = params.get("plant")
    if rec is None:
        raise ConfigError(
            "the design file records no plant (written from the tables alone, or before plants were recorded); "
            "pass the model: simulate(system=...)"
        )
    data = {k: v for k, v in params.items() if k not in _META_KEYS}
    tau = data.pop("tau", None) if params.get("actuator") == "speed_loop" else None
    name = rec.get("name", "the plant")
    if "family" in rec:
        family = get_family(rec["family"])
        try:
            system = family.from_params(data)
        except (KeyError, TypeError, ValueError, SwingupError) as exc:
            raise DesignFileError(f"the recorded parameters do not build a {rec['family']} plant ({_one_line(exc)})") from None
    elif "file" in rec:
        if plant_file is None:
            raise ConfigError(
                f"the design's plant {name!r} comes from the plant file {rec['file']!r}: pass that file (plant_file=..., "
                "--plant-file) to rebuild it; a design file never runs code"
            )
        from .plant_file import load_plant_file

        source = load_plant_file(plant_file, sha256=rec["sha256"])
        try:
            system = source.system.with_params(**data)
        except SwingupError as exc:
            raise DesignFileError(f"the recorded parameters do not fit the plant of {source.path.name} ({_one_line(exc)})") from None
    else:
        raise ConfigError(
            f"the design's plant {name!r} was built in Python and is of no registered family, so the file cannot rebuild it; "
            "pass the model: simulate(system=...)"
        )
    if tau is not None:
        system = with_speed_loop(system, float(tau))
    if tuple(system.state_names) != tuple(tables.state_names) or tuple(system.input_names) != tuple(tables.input_names):
        raise DesignFileError(
            f"the recorded plant has the states {list(system.state_names)} and inputs {list(system.input_names)}, "
            f"the tables {list(tables.state_names)} and {list(tables.input_names)}"
        )
    return system


def design_tables(design: Any, *, system: Any = None, bounds: DesignBounds | None = None, sensors: Any = None) -> DesignTables:
    """The exported tables of a design (on the grid of its gains).

    Parameters
    ----------
    design : Design or GainSchedule
        A :class:`~swingup.pipeline.Design`, or the :class:`~swingup.lqr.GainSchedule` of the
        stage-by-stage API (``tvlqr(...)``).
    system : System, optional
        The design model of a gain schedule (a design brings its own): its parameters and what it is
        are recorded, so :meth:`DesignTables.simulate` can run the loaded file. Without it the file
        holds the tables and what the states are.
    bounds : DesignBounds, optional
        The limits of a gain schedule (a design's come from its case).
    sensors : Sensors, optional
        The rig's sensors the design runs with (``"sensors"``: ``swingup export`` builds the C module's
        estimator from them).

    The ``params`` JSON is the model's ``params_json()`` with the meaning of every state and input
    (``"states"``, ``"inputs"``), the plant (``"plant"``), the case's input bounds and track
    (``"bounds"``) and its run length (``"run"``), module notes.
    """
    case = getattr(design, "case", None)
    gains = design.gains if hasattr(design, "gains") else design
    if system is None and gains is not design:
        system = getattr(design, "system", None)
    needed = ("t", "x_ref", "u_ref", "K", "S", "Q", "R") + (("states", "inputs") if system is None else ())
    if not all(hasattr(gains, k) for k in needed):
        raise ConfigError(
            f"write_design takes a Design (swingup.pipeline.design) or a GainSchedule (swingup.lqr.tvlqr), got {type(design).__name__}"
        )
    if system is not None:
        params = _decode_params(system.params_json())
        params.pop("angle_states", None)
        params["plant"] = plant_record(system)
        states, inputs = system.states, system.inputs
        if tuple(system.state_names) != tuple(gains.state_names):
            raise ShapeError(f"the system has the states {list(system.state_names)}, the gains {list(gains.state_names)}")
    else:
        params, states, inputs = {}, gains.states, gains.inputs
    params["states"] = [dataclasses.asdict(st) for st in states]
    params["inputs"] = [dataclasses.asdict(i) for i in inputs]
    limits = (_design_bounds(design) if bounds is None else bounds).as_json()
    if limits:
        params["bounds"] = limits
    if case is not None:
        params["run"] = {"t_end": float(case.t_end)}
    if sensors is not None:
        params["sensors"] = sensors.as_dict()
    return DesignTables(
        t=gains.t,
        x_ref=gains.x_ref,
        u_ref=gains.u_ref,
        K=gains.K,
        S=gains.S,
        Q=gains.Q,
        R=gains.R,
        state_names=tuple(gains.state_names),
        input_names=tuple(gains.input_names),
        params=json.dumps(params),
        angle_mask=np.asarray(gains.angle_mask, dtype=bool),
    )


def _design_bounds(design: Any) -> DesignBounds:
    """The input bounds (when all finite) and the track of a design's case, if it has one."""
    case = getattr(design, "case", None)
    if case is None:
        return DesignBounds()
    ub = case.problem.u_bounds
    lo = hi = None
    if ub is not None and np.all(np.isfinite(ub[0])) and np.all(np.isfinite(ub[1])):
        lo, hi = (tuple(float(v) for v in np.asarray(b, dtype=float).reshape(-1)) for b in ub)
    track = case.track
    return DesignBounds(lo, hi, None if track is None or not math.isfinite(track) else float(track))


def write_design(
    design: Any,
    out_dir: str | os.PathLike[str],
    *,
    formats: Iterable[str] = FORMATS,
    system: Any = None,
    bounds: DesignBounds | None = None,
    sensors: Any = None,
) -> dict[str, Path]:
    """Write a design's tables to ``out_dir/design.npz``, ``design.csv`` and ``design.mat``.

    Parameters
    ----------
    design : Design or GainSchedule
        A design from :func:`swingup.pipeline.design`, or the gains of the stage-by-stage API
        (:func:`swingup.lqr.tvlqr`; pass its ``system`` to record the plant, :func:`design_tables`).
    out_dir : path-like
        Output folder (created if needed). Each file is written to a temporary name in it and renamed
        into place, so an existing file is replaced whole or not at all.
    formats : iterable of {"npz", "csv", "mat"}
        Which files to write.
    system : System, optional
        The design model of a gain schedule.
    bounds : DesignBounds, optional
        The input bounds and track of a gain schedule.
    sensors : Sensors, optional
        The rig's sensors (recorded for the C module's estimator, :func:`design_tables`).

    Returns
    -------
    dict of str to Path
        The path written for each format.

    Raises
    ------
    ConfigError
        For an unknown format, or an object that is neither a design nor a gain schedule.
    OutputError
        When ``out_dir`` names a file or cannot be written.
    """
    return design_tables(design, system=system, bounds=bounds, sensors=sensors).write(out_dir, formats=formats)


# ---------------------------------------------------------------------------------------------- writers
def _write_npz(tables: DesignTables, path: Path) -> None:
    with atomic_open(path, "wb") as fh:
        np.savez(fh, allow_pickle=False, **tables.arrays())  # data only: an object array is refused


def _write_csv(tables: DesignTables, path: Path) -> None:
    rows = tables.csv_rows()
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(tables.csv_header())
        for r in rows:
            writer.writerow([format(float(v), ".17g") for v in r])


def _write_mat(tables: DesignTables, path: Path) -> None:
    from scipy.io import savemat

    data: dict[str, Any] = dict(tables.arrays())
    data["state_names"] = np.array(list(tables.state_names), dtype=object)
    data["input_names"] = np.array(list(tables.input_names), dtype=object)
    data["params"] = tables.params
    with atomic_open(path, "wb") as fh:
        # scipy writes to an open file as its documentation says; the stub names paths only
        savemat(fh, data, oned_as="column", do_compression=True)  # type: ignore[arg-type]


_WRITERS = {"npz": _write_npz, "csv": _write_csv, "mat": _write_mat}


# ---------------------------------------------------------------------------------------------- readers
_DEFLATE_MAX_RATIO = 1032
"""The most deflate can expand its input (a 258-byte match coded in 2 bits)."""
_CHUNK = 1 << 20
_CSV_HEADER_MAX = 1 << 20
_CSV_VALUE_MAX = 32  # characters of one number as written (17 significant digits) with its comma


def _size_text(n: int, *, exact: bool = True) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}" + (f" ({n:,d} bytes)" if exact else "")
    return f"{n:,d} bytes"


def _limit(max_bytes: int | None) -> int:
    if max_bytes is None:
        return DEFAULT_MAX_DESIGN_BYTES
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)) or max_bytes <= 0:
        raise ConfigError(f"max_bytes must be a positive number of bytes, got {max_bytes!r}")
    return int(max_bytes)


def _limit_error(source: str, need: int, limit: int, basis: str) -> ResourceLimitError:
    return ResourceLimitError(
        f"{source}: loading it needs about {_size_text(need)} {basis}, more than the limit of "
        f"{_size_text(limit)}; if you trust the file, raise the limit with max_bytes=... (Python) or "
        "--max-design-bytes (command line)"
    )


def _printable(text: str) -> str:
    """``text`` with every character that is not printable escaped: it stays on one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _one_line(exc: BaseException) -> str:
    text = _printable(" ".join(str(exc).split())) or type(exc).__name__
    return text if len(text) <= 200 else text[:200] + "..."


@contextlib.contextmanager
def _damaged(source: str, member: str | None = None) -> Iterator[None]:
    """Turn what a reader raises on a damaged file into one line: not a design file, or truncated."""
    try:
        yield
    except SwingupError:
        raise
    except MemoryError:
        raise
    except OSError as exc:
        raise DesignFileError(f"cannot read {source}: {exc.strerror or _one_line(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - the zip, npy and MAT readers raise many types on damaged input
        where = f" (member {member})" if member else ""
        raise DesignFileError(f"{source} is not a swingup design file or is truncated{where}: {_one_line(exc)}") from None


def _check_keys(found: Iterable[str], unknown: Sequence[str], source: str) -> None:
    keys = set(found)
    missing = [k for k in NPZ_KEYS if k not in keys]
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"lacks {', '.join(missing)}")
        if unknown:
            parts.append(f"has unknown keys {', '.join(sorted(_printable(str(k))[:64] for k in unknown))}")
        raise DesignFileError(f"{source} {' and '.join(parts)}; a design file holds exactly: {', '.join(NPZ_KEYS)}")


def _dtype_problem(dtype: np.dtype, key: str) -> str | None:
    """Why an array of ``dtype`` cannot be the member ``key`` of a design file (``None``: it can)."""
    if dtype.hasobject:
        return f"holds Python objects (dtype {dtype}); a design file holds only numbers and text, never pickles"
    if key in _STRING_KEYS:
        return None if dtype.kind == "U" else f"must be unicode text, got dtype {dtype}"
    if dtype.kind == "c":
        return f"is complex (dtype {dtype}); a design holds real floating-point arrays"
    if dtype.kind != "f":
        return f"must be a floating-point array, got dtype {dtype}"
    return None


def _file_names(values: Iterable[Any], what: str, source: str) -> tuple[str, ...]:
    try:
        return tuple(check_identifiers(values, what, error=DesignFileError))
    except DesignFileError as exc:
        raise DesignFileError(f"{source}: {exc}") from None


def _tables_from(data: Mapping[str, Any], source: str) -> DesignTables:
    """The checked tables of a file's members; every refusal names the file."""
    try:
        return DesignTables(
            t=data["t"],
            x_ref=data["x_ref"],
            u_ref=data["u_ref"],
            K=data["K"],
            S=data["S"],
            Q=data["Q"],
            R=data["R"],
            state_names=data["state_names"],
            input_names=data["input_names"],
            params=data["params"],
        )
    except DesignFileError:
        raise
    except SwingupError as exc:
        raise DesignFileError(f"{source}: {exc}") from None


# ------------------------------------------------------------------ NPZ
@dataclass(frozen=True)
class _NpyMember:
    """A member of an NPZ archive as its ``.npy`` header declares it."""

    info: zipfile.ZipInfo
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran: bool
    offset: int

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def _npz_members(archive: zipfile.ZipFile, source: str, limit: int) -> dict[str, zipfile.ZipInfo]:
    """The archive's entries by key, checked against the key list, the zip sizes and the limit."""
    by_key: dict[str, zipfile.ZipInfo] = {}
    unknown: list[str] = []
    for info in archive.infolist():
        name = info.filename
        key = name[:-4] if name.endswith(".npy") else name
        if key not in NPZ_KEYS:
            unknown.append(key)
            continue
        if key in by_key:
            raise DesignFileError(f"{source} holds the member {name} twice; a design file holds each array once")
        by_key[key] = info
    _check_keys(by_key, unknown, source)
    for info in by_key.values():
        name = info.filename
        if info.flag_bits & 0x1:
            raise DesignFileError(f"{source}: member {name} is encrypted; a design file is a plain NPZ archive")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise DesignFileError(
                f"{source}: member {name} uses zip compression method {info.compress_type}; "
                "NumPy writes stored or deflated members only"
            )
        if info.compress_type == zipfile.ZIP_STORED and info.compress_size != info.file_size:
            raise DesignFileError(
                f"{source}: member {name} declares {info.file_size:,d} bytes but stores {info.compress_size:,d}: "
                "the archive is forged or corrupt"
            )
        if info.file_size > _DEFLATE_MAX_RATIO * info.compress_size + 4096:
            raise DesignFileError(
                f"{source}: member {name} declares {info.file_size:,d} bytes from {info.compress_size:,d} compressed "
                "bytes, more than deflate can expand: the archive is forged or corrupt"
            )
    total = sum(info.file_size for info in by_key.values())
    if total > limit:
        packed = sum(info.compress_size for info in by_key.values())
        raise _limit_error(source, total, limit, f"as its zip entries declare, from {_size_text(packed, exact=False)} compressed")
    return by_key


def _npy_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, source: str) -> _NpyMember:
    """Read only the ``.npy`` header of a member; check its dtype and its size against the zip entry."""
    name = info.filename
    with _damaged(source, name), archive.open(info) as fh:
        version = npy_format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = npy_format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = npy_format.read_array_header_2_0(fh)
        else:
            raise DesignFileError(f"{source}: member {name} is in .npy format {version[0]}.{version[1]}; design files use 1.0 or 2.0")
        offset = fh.tell()
    problem = _dtype_problem(dtype, key)
    if problem:
        raise DesignFileError(f"{source}: {key} {problem}")
    if any(d < 0 for d in shape):
        raise DesignFileError(f"{source}: member {name} declares the shape {shape}")
    member = _NpyMember(info, tuple(int(d) for d in shape), dtype, bool(fortran), int(offset))
    if member.offset + member.nbytes != info.file_size:
        raise DesignFileError(
            f"{source}: member {name} is truncated or inconsistent: its header declares shape {member.shape} of "
            f"{dtype} ({member.nbytes:,d} bytes), the archive holds {info.file_size - member.offset:,d} bytes of data"
        )
    return member


def _check_npz_layout(members: Mapping[str, _NpyMember], source: str) -> None:
    """The shapes of the members fit together (from their headers: before any data is read)."""
    t, states, inputs = (members[k].shape for k in ("t", "state_names", "input_names"))
    if len(t) != 1 or t[0] < 2:
        raise DesignFileError(f"{source}: t must be a 1-D grid of at least 2 points, the file declares shape {t}")
    for key, shape in (("state_names", states), ("input_names", inputs)):
        if len(shape) != 1 or shape[0] < 1:
            raise DesignFileError(f"{source}: {key} must be a 1-D array of at least one name, the file declares shape {shape}")
    if members["params"].shape not in ((), (1,)):
        raise DesignFileError(f"{source}: params must be one JSON string, the file declares shape {members['params'].shape}")
    N, n, m = t[0], states[0], inputs[0]
    for key, shape in _expected_shapes(N, n, m).items():
        if members[key].shape != shape:
            raise DesignFileError(
                f"{source}: {key} must have shape {shape} for N = {N} grid points (t), n = {n} state names and "
                f"m = {m} input names; the file declares {members[key].shape}"
            )


def _npy_data(archive: zipfile.ZipFile, member: _NpyMember, source: str) -> np.ndarray:
    """The member's data, read in chunks into an array of the checked size (the zip CRC is verified)."""
    arr = np.empty(math.prod(member.shape), dtype=member.dtype)
    raw = arr.view(np.uint8)
    name = member.info.filename
    with _damaged(source, name), archive.open(member.info) as fh:
        fh.seek(member.offset)
        pos = 0
        while pos < raw.size:
            chunk = fh.read(min(_CHUNK, raw.size - pos))
            if not chunk:
                raise DesignFileError(f"{source}: member {name} is truncated after {pos:,d} of {raw.size:,d} bytes of data")
            raw[pos : pos + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
            pos += len(chunk)
    return arr.reshape(member.shape, order="F" if member.fortran else "C")


def _read_npz(path: Path, limit: int) -> DesignTables:
    src = str(path)
    with _damaged(src):
        archive = zipfile.ZipFile(path)
    with archive:
        infos = _npz_members(archive, src, limit)
        members = {key: _npy_member(archive, info, key, src) for key, info in infos.items()}
        _check_npz_layout(members, src)
        data: dict[str, Any] = {}
        # the names first: a crafted name is refused before the large tables are read
        for key, what in (("state_names", "state name"), ("input_names", "input name")):
            data[key] = _file_names(_npy_data(archive, members[key], src), what, src)
        data["params"] = str(_npy_data(archive, members["params"], src).reshape(-1)[0])
        for key in _ARRAY_KEYS:
            data[key] = _npy_data(archive, members[key], src)
    return _tables_from(data, src)


# ------------------------------------------------------------------ MAT
def _inflated_size(fh: BinaryIO, nbytes: int, budget: int) -> int:
    """Bytes a zlib stream of ``nbytes`` inflates to, counted in chunks (never held); stops above ``budget``."""
    inflater = zlib.decompressobj()
    left, out = nbytes, 0
    while left > 0 and not inflater.eof and out <= budget:
        chunk = fh.read(min(left, 1 << 16))
        if not chunk:
            raise EOFError("the file ends inside a compressed variable")
        left -= len(chunk)
        while chunk and out <= budget and not inflater.eof:
            out += len(inflater.decompress(chunk, _CHUNK))
            chunk = inflater.unconsumed_tail
    fh.seek(left, os.SEEK_CUR)
    return out


def _check_mat_size(path: Path, limit: int) -> None:
    """Refuse a MAT file whose variables take more than ``limit`` bytes, before :func:`scipy.io.loadmat`.

    A MAT 5 file is a sequence of tagged variables; a compressed one is inflated as a stream and only
    counted. Other files (MAT 4, or not a MAT file) are read uncompressed: their size is the bound.
    """
    src = str(path)
    size = path.stat().st_size
    with _damaged(src), open(path, "rb") as fh:
        head = fh.read(128)
        if len(head) < 128 or head[126:128] not in (b"IM", b"MI"):
            total = size
        else:
            order = "<" if head[126:128] == b"IM" else ">"
            (version,) = struct.unpack(order + "H", head[124:126])
            if version >> 8 == 2:
                raise DesignFileError(f"{src} is a MATLAB 7.3 (HDF5) file; save the design with save(..., '-v7') or write_design")
            total = 0
            while total <= limit:
                tag = fh.read(8)
                if not tag:
                    break
                if len(tag) < 8:
                    raise EOFError("the file ends inside a variable's tag")
                mtype, nbytes = struct.unpack(order + "II", tag)
                if mtype >> 16:  # a small element holds its data in the tag
                    total += 4
                elif mtype == 15:  # miCOMPRESSED
                    total += _inflated_size(fh, nbytes, limit - total)
                else:
                    if fh.tell() + nbytes > size:
                        raise EOFError(f"a variable declares {nbytes:,d} bytes beyond the end of the file")
                    total += nbytes
                    fh.seek(nbytes, os.SEEK_CUR)
    if total > limit:
        raise _limit_error(src, total, limit, "for its variables, decompressed")


def _mat_text(value: Any) -> Any:
    """MATLAB cells and char arrays load as nested arrays; reduce to the scalar inside."""
    while isinstance(value, np.ndarray):
        if value.size != 1:
            break
        value = value.reshape(-1)[0]
    return value


def _mat_names(value: Any, key: str, what: str, source: str) -> tuple[str, ...]:
    arr = np.asarray(value, dtype=object).reshape(-1)
    texts = [_mat_text(v) for v in arr]
    bad = [i for i, v in enumerate(texts) if not isinstance(v, str)]
    if bad:
        raise DesignFileError(f"{source}: {key} must be a cell array of names, entry {bad[0] + 1} is {_short(texts[bad[0]])}")
    return _file_names(texts, what, source)


def _read_mat(path: Path, limit: int) -> DesignTables:
    from scipy.io import loadmat

    src = str(path)
    _check_mat_size(path, limit)
    with _damaged(src):
        raw = loadmat(str(path), squeeze_me=False, chars_as_strings=True)
    keys = [k for k in raw if not k.startswith("__")]
    _check_keys(keys, [k for k in keys if k not in NPZ_KEYS], src)
    data: dict[str, Any] = {
        "state_names": _mat_names(raw["state_names"], "state_names", "state name", src),
        "input_names": _mat_names(raw["input_names"], "input_names", "input name", src),
    }
    params = _mat_text(raw["params"])
    if not isinstance(params, str):
        raise DesignFileError(f"{src}: params must be one JSON string, got {_short(params)}")
    data["params"] = params
    for key in _ARRAY_KEYS:
        arr = np.asarray(raw[key])
        problem = _dtype_problem(arr.dtype, key)
        if problem:
            raise DesignFileError(f"{src}: {key} {problem}")
        data[key] = arr
    # MATLAB stores t as a column and drops trailing singleton dimensions
    if data["t"].ndim == 2 and 1 in data["t"].shape:
        data["t"] = data["t"].reshape(-1)
    N, n, m = data["t"].size, len(data["state_names"]), len(data["input_names"])
    for key, shape in (("u_ref", (N, m)), ("K", (N, m, n))):
        if data[key].size == math.prod(shape):
            data[key] = data[key].reshape(shape)
    return _tables_from(data, src)


_READERS = {".npz": _read_npz, ".mat": _read_mat}


_FILE_SLACK = 1 << 16
"""Bytes by which a file may exceed the limit (its zip or MAT headers)."""


def _design_path(path: str | os.PathLike[str], limit: int) -> Path:
    """The path of an existing, non-empty design file no larger than the limit allows."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"design file {str(p)!r} not found; write one with `swingup run` (design.npz in its output folder)")
    size = p.stat().st_size
    if size == 0:
        raise DesignFileError(f"{p} is empty (0 bytes): not a swingup design file; write one with write_design or `swingup run`")
    if size > limit + _FILE_SLACK:
        raise _limit_error(str(p), size, limit, "for the file itself")
    return p


def load_design(path: str | os.PathLike[str], *, max_bytes: int | None = None, verify: bool = True) -> DesignTables:
    """Load a design file written by :func:`write_design` (``.npz`` or ``.mat``).

    The file is data: it is read without pickles and checked before it is used (the list is in the
    module notes, "Loading a file"): members, dtypes and shapes, the size it declares, the time grid,
    finite values, the weights, the names (identifiers) and the ``params`` structure.

    Parameters
    ----------
    path : path-like
        ``design.npz`` or ``design.mat``.
    max_bytes : int, optional
        The most data the file may declare (default :data:`DEFAULT_MAX_DESIGN_BYTES`, 1 GiB),
        checked before anything is allocated.
    verify : bool
        Check the file against the manifest in its folder's ``summary.json`` and log one warning
        when the folder has no summary (its run did not finish) or the file differs from what the
        run recorded (size or SHA-256). ``False`` skips the check.

    Returns
    -------
    DesignTables
        The tables with the angle mask inferred by the rule of :func:`angle_mask_from`.

    Raises
    ------
    ConfigError
        If the file does not exist or has another extension, or ``max_bytes`` is not a positive integer.
    DesignFileError
        If the file is empty, truncated, corrupt or not a design file, or its content fails a check;
        the message names the file and what is wrong.
    ResourceLimitError
        If the file declares more than ``max_bytes`` of data (the message gives both sizes).

    Examples
    --------
    >>> import tempfile
    >>> from swingup.pipeline import design
    >>> from swingup.io import load_design, write_design
    >>> path = write_design(design("paper"), tempfile.mkdtemp(), formats=["npz"])["npz"]
    >>> ctrl = load_design(path).controller()
    >>> ctrl.horizon
    2.0
    """
    limit = _limit(max_bytes)
    p = Path(path)
    reader = _READERS.get(p.suffix.lower())
    if reader is None:
        raise ConfigError(
            f"cannot load a design from {p.name!r}: valid extensions are {', '.join(_READERS)} "
            "(design.csv holds only the tables: read it with load_design_csv, or load the .npz or .mat file)"
        )
    p = _design_path(p, limit)
    if verify:
        warn_if_unverified(p, _log)
    return reader(p, limit)


def load_design_csv(path: str | os.PathLike[str], *, max_bytes: int | None = None) -> CsvTables:
    """Read the tables of a ``design.csv`` written by :func:`write_design`.

    The header must be ``t``, the state names, the input names and ``K_<input>_<state>`` for every
    gain entry, in the order :meth:`DesignTables.csv_header` gives; every row holds one number per
    column. The angle states follow the name rule of :func:`angle_mask_from` (the CSV file holds no
    ``params`` to say otherwise).

    Parameters
    ----------
    path : path-like
        The CSV file.
    max_bytes : int, optional
        The most memory the tables may take (rows x columns x 8 bytes, counted before they are
        read; default :data:`DEFAULT_MAX_DESIGN_BYTES`). A longer file is refused too.

    Returns
    -------
    CsvTables

    Raises
    ------
    ConfigError
        If the file does not exist, or ``max_bytes`` is not a positive integer.
    DesignFileError
        A header that is not the one above, names that are not identifiers, a row with another
        number of values than the header (a ragged row), a value that is not a finite number, a
        time grid that is not uniform and increasing; the message gives the line.
    ResourceLimitError
        If the tables would take more than ``max_bytes``.

    Examples
    --------
    >>> import tempfile
    >>> from swingup.pipeline import design
    >>> from swingup.io import load_design_csv, write_design
    >>> path = write_design(design("paper"), tempfile.mkdtemp(), formats=["csv"])["csv"]
    >>> tables = load_design_csv(path)
    >>> tables.K.shape, tables.angle_mask.tolist()
    ((2001, 1, 4), [True, False, False, False])
    """
    limit = _limit(max_bytes)
    p = _design_path(path, limit)
    src = str(p)
    with _damaged(src), open(p, newline="", encoding="utf-8-sig") as fh:  # a byte-order mark is not a header cell
        header = _csv_cells(fh.readline(_CSV_HEADER_MAX), 1, src, _CSV_HEADER_MAX)
        if not header:
            raise DesignFileError(f"{src} has no header line; a design.csv starts with t, the state names, ...")
        states, inputs = _csv_names(header, src)
        width = len(header)
        line_max = width * _CSV_VALUE_MAX + 64
        rows = 0
        for lineno, line in enumerate(iter(lambda: fh.readline(line_max), ""), start=2):
            cells = _csv_cells(line, lineno, src, line_max)
            if cells and len(cells) != width:
                raise DesignFileError(f"{src}: line {lineno} has {len(cells)} values, the header has {width} columns (a ragged row)")
            rows += bool(cells)
        need = rows * width * 8
        if need > limit:
            raise _limit_error(src, need, limit, f"for {rows:,d} rows of {width} numbers")
        fh.seek(0)
        fh.readline(_CSV_HEADER_MAX)
        values = np.empty((rows, width))
        k = 0
        for lineno, line in enumerate(iter(lambda: fh.readline(line_max), ""), start=2):
            cells = _csv_cells(line, lineno, src, line_max)
            if cells:
                values[k] = [_csv_number(c, lineno, col, src) for c, col in zip(cells, header, strict=True)]
                k += 1
    N, n, m = rows, len(states), len(inputs)
    try:
        return CsvTables(
            t=values[:, 0],
            x_ref=values[:, 1 : 1 + n],
            u_ref=values[:, 1 + n : 1 + n + m],
            K=values[:, 1 + n + m :].reshape(N, m, n),
            state_names=states,
            input_names=inputs,
        )
    except SwingupError as exc:
        raise DesignFileError(f"{src}: {exc}") from None


def _csv_cells(line: str, lineno: int, source: str, longest: int) -> list[str]:
    """The fields of one line (``[]`` for a blank one); a line longer than ``longest`` is refused unread."""
    if len(line) >= longest and not line.endswith(("\n", "\r")):
        raise DesignFileError(f"{source}: line {lineno} is longer than {longest:,d} characters; not a design.csv row")
    if not line.strip():
        return []
    return [c.strip() for c in next(csv.reader([line]))]


def _csv_names(header: list[str], source: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The state and input names of a ``design.csv`` header (``t``, states, inputs, ``K_<input>_<state>``)."""
    if header[0] != "t":
        raise DesignFileError(f"{source}: the first column must be t, got {_short(header[0])}")
    _file_names(header[1:], "column name", source)
    width = len(header)
    for n in range(1, width):
        m = width // (1 + n) - 1
        if m < 1 or (1 + n) * (1 + m) != width:
            continue
        states, inputs = tuple(header[1 : 1 + n]), tuple(header[1 + n : 1 + n + m])
        if header == _csv_header(states, inputs):
            return states, inputs
    raise DesignFileError(
        f"{source}: the header is not t, the state names, the input names and K_<input>_<state> for every gain "
        f"(as write_design writes it): {_short(', '.join(header))}"
    )


def _csv_number(cell: str, lineno: int, column: str, source: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise DesignFileError(f"{source}: line {lineno}, column {column}: {_short(cell)} is not a number") from None
    if not math.isfinite(value):
        raise DesignFileError(f"{source}: line {lineno}, column {column}: {cell} is not a finite number")
    return value
