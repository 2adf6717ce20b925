"""An animated GIF of a cart-pendulum run: cart, every link, the track and its end stops, a time stamp.

The animation draws the cart-pendulum family only; whether a plant is one is what its model says
(``System.info["family"]``, :func:`animates`), never its state names.

The frames are drawn with Matplotlib's Agg renderer on one small figure whose artists are reused
(the static background is rendered once and restored for every frame, only the moving artists are
redrawn) and assembled into a GIF with Pillow, with one palette shared by every frame. A 4 s run
at 25 frames per second takes about a second.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from PIL import Image

from .._util.files import atomic_open
from .._util.outputs import ensure_dir
from ..errors import ShapeError
from ..models.families.cart_pendulum import link_positions, links_from_params
from .labels import state_labels

if TYPE_CHECKING:  # pragma: no cover
    from ..models.system import System
    from ..simulation import SimulationResult

ANIMATED_FAMILIES = ("cart_pendulum",)
"""The model families :func:`save_animation` draws."""

_LINK_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def animates(system: System) -> bool:
    """Whether :func:`save_animation` draws ``system``: its model family is one of :data:`ANIMATED_FAMILIES`."""
    from ..models.families.cart_pendulum import is_cart_pendulum

    return is_cart_pendulum(system)


def frame_times(t_end: float, fps: float) -> np.ndarray:
    """The frame times ``0, 1/fps, ...`` up to ``t_end`` (inclusive, within 1e-9 s)."""
    if not (np.isfinite(fps) and fps > 0):
        raise ShapeError(f"fps must be a positive number, got {fps}")
    if not (np.isfinite(t_end) and t_end >= 0):
        raise ShapeError(f"the animated time span must be finite and non-negative, got {t_end}")
    k = int(np.floor(t_end * fps + 1e-9))
    return np.arange(k + 1) / float(fps)


class _Quantizer:
    """Maps RGB frames exactly to the nearest colour of one fixed palette (shared by every frame).

    The palette is the median cut of the first frame; the nearest palette entry of every colour met
    is remembered in a table over all 2^24 colours, so later frames cost one table look-up per pixel.
    """

    _UNSET = 255

    def __init__(self, palette: np.ndarray) -> None:
        self.palette = np.asarray(palette, dtype=np.int32).reshape(-1, 3)[: self._UNSET]
        self.flat = [int(v) for v in self.palette.reshape(-1)]
        self.table = np.full(1 << 24, self._UNSET, dtype=np.uint8)

    @classmethod
    def from_frame(cls, rgb: np.ndarray, colors: int = 96) -> _Quantizer:
        q = Image.fromarray(np.ascontiguousarray(rgb)).quantize(
            colors=colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
        )
        pal = np.asarray(q.getpalette() or [255, 255, 255], dtype=np.int32).reshape(-1, 3)
        used = np.unique(np.asarray(q))
        return cls(pal[used[used < pal.shape[0]]])

    def __call__(self, rgb: np.ndarray) -> Image.Image:
        packed = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
        idx = self.table[packed]
        missing = idx == self._UNSET
        if missing.any():
            cols = np.unique(packed[missing])
            c = np.stack([(cols >> 16) & 255, (cols >> 8) & 255, cols & 255], axis=1).astype(np.int32)
            d = ((c[:, None, :] - self.palette[None, :, :]) ** 2).sum(axis=2)
            self.table[cols] = np.argmin(d, axis=1).astype(np.uint8)
            idx = self.table[packed]
        im = Image.frombytes("P", (idx.shape[1], idx.shape[0]), np.ascontiguousarray(idx).tobytes())
        im.putpalette(self.flat)
        return im


def _track_text(system: System, track: float) -> str:
    """``|x| = 0.52 m``, from the symbol and unit of the cart's position (the position state)."""
    pos = [k for k, st in enumerate(system.states) if st.kind == "position"]
    if not pos:  # pragma: no cover - every member of the family has the cart's position
        return f"track end {track:g}"
    lab = state_labels(system.states)[pos[0]]
    return f"$|{lab.math}|$ = {track:g}" + (f" {lab.unit}" if lab.unit else "")


def _param_mapping(system: System, params: object | None) -> dict[str, float]:
    if params is None:
        return system.params
    if isinstance(params, Mapping):
        out = system.params
        for k, v in params.items():
            if k not in out:
                raise ShapeError(f"unknown parameter {k!r} of {system.name!r}; valid: {', '.join(out)}")
            out[k] = float(v)
        return out
    pv = np.asarray(params, dtype=float).reshape(-1)
    if pv.size != len(system.param_names):
        raise ShapeError(f"params must have {len(system.param_names)} entries ({', '.join(system.param_names)}), got {pv.size}")
    return dict(zip(system.param_names, map(float, pv), strict=True))


def save_animation(
    system: System,
    result: SimulationResult,
    path: str | Path,
    *,
    fps: float = 25,
    params: Mapping[str, float] | object | None = None,
    max_seconds: float | None = None,
) -> Path:
    """Write an animated GIF of a cart-pendulum run.

    Each frame shows the track with its end stops (``result.criteria.track``, when set), the cart,
    every link of the chain (positions from :func:`swingup.models.link_positions`), the reference
    pose faintly, and the time stamp.

    Parameters
    ----------
    system : System
        A member of the cart-pendulum family (:func:`swingup.models.families.cart_pendulum`).
    result : SimulationResult
        A run of that system.
    path : str or Path
        The GIF to write (its folder is created if needed).
    fps : float
        Frames per second of simulated time; the GIF plays in real time.
    params : mapping or array_like, optional
        Geometry to draw (link lengths): a name -> value mapping of some parameters, or the whole
        parameter vector (default: the system's nominal parameters).
    max_seconds : float, optional
        Animate only the first ``max_seconds`` of the run.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShapeError
        If ``system`` is not a cart pendulum, if ``result`` does not have its states, or for a
        non-positive ``fps`` / ``max_seconds``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from swingup.pipeline import design
    >>> from swingup.viz import save_animation
    >>> d = design("paper")
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = save_animation(d.system, d.simulate(), pathlib.Path(tmp) / "run.gif", max_seconds=1.0)
    ...     p.stat().st_size > 0
    True
    """
    if not animates(system):
        raise ShapeError(f"save_animation draws cart pendulums only; {system.name!r} is not of the cart-pendulum family")
    t = np.asarray(result.t, dtype=float)
    X = np.asarray(result.x, dtype=float)
    if X.ndim != 2 or X.shape[1] != system.n_states or X.shape[0] != t.size or t.size < 1:
        raise ShapeError(
            f"the run does not fit the system: {system.n_states} states expected, x has shape {X.shape} for {t.size} times"
        )
    if tuple(result.state_names) != tuple(system.state_names):
        raise ShapeError(f"the run's states {result.state_names} are not the system's {system.state_names}")
    if max_seconds is not None and not (np.isfinite(max_seconds) and max_seconds > 0):
        raise ShapeError(f"max_seconds must be positive, got {max_seconds}")
    pmap = _param_mapping(system, params)
    _, links = links_from_params(pmap)
    span = t[-1] - t[0]
    if max_seconds is not None:
        span = min(span, float(max_seconds))
    tf = t[0] + frame_times(span, fps)
    idx = np.clip(np.searchsorted(t, tf - 1e-9), 0, t.size - 1)
    pos = link_positions(system, X[idx], pmap)  # (F, nl + 1, 2)
    xr = getattr(result, "x_ref", None)
    ref = None
    if xr is not None and np.shape(xr) == X.shape:
        ref = link_positions(system, np.asarray(xr, dtype=float)[idx], pmap)
    track = getattr(getattr(result, "criteria", None), "track", None)

    # ---- geometry of the view
    reach = float(sum(ln.L for ln in links))
    cart_w, cart_h = 0.32 * reach, 0.13 * reach
    finite = pos[np.all(np.isfinite(pos), axis=(1, 2))]
    xs = [finite[..., 0].min(), finite[..., 0].max()] if finite.size else [-reach, reach]
    if track is not None:
        xs += [-float(track), float(track)]
    margin = 0.12 * reach
    x_lo, x_hi = min(xs) - cart_w / 2 - margin, max(xs) + cart_w / 2 + margin
    if track is not None:  # centre the view on the track
        x_hi = max(abs(x_lo), abs(x_hi))
        x_lo = -x_hi
    y_lo, y_hi = -reach - margin - 0.4 * cart_h, reach + margin + 0.2 * reach
    width_in = 4.8
    height_in = float(np.clip(width_in * (y_hi - y_lo) / (x_hi - x_lo), 1.6, 4.8))
    # widen the x-range when the figure height was clipped, so that the aspect stays equal
    x_mid = 0.5 * (x_lo + x_hi)
    half = 0.5 * (y_hi - y_lo) * width_in / height_in
    x_lo, x_hi = x_mid - half, x_mid + half

    dpi = 100
    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()
    # static background: the rail, the end stops, the upright direction
    rail_lo, rail_hi = (-float(track), float(track)) if track is not None else (x_lo, x_hi)
    ax.plot([rail_lo, rail_hi], [-cart_h / 2 - 0.01 * reach] * 2, color="#7f7f7f", linewidth=2.0, solid_capstyle="butt")
    if track is not None:
        for s in (-1.0, 1.0):
            ax.plot([s * track] * 2, [-cart_h, cart_h * 0.8], color="#c44e52", linewidth=3.0, solid_capstyle="butt")
        ax.text(track, -cart_h - 0.03 * reach, _track_text(system, track), ha="right", va="top", fontsize=7, color="#c44e52")
    ax.text(0.99, 0.97, "closed loop" if getattr(result, "closed_loop", True) else "open loop",
            transform=ax.transAxes, ha="right", va="top", fontsize=8, color="#444444")

    # moving artists
    ghost = None
    if ref is not None:
        (ghost,) = ax.plot([], [], color="#bbbbbb", linewidth=2.5, solid_capstyle="round", animated=True)
    cart = Rectangle((0.0, 0.0), cart_w, cart_h, facecolor="#4d4d4d", edgecolor="none", animated=True)
    ax.add_patch(cart)
    segs = []
    for i in range(len(links)):
        (ln,) = ax.plot([], [], color=_LINK_COLOURS[i % len(_LINK_COLOURS)], linewidth=3.0,
                        solid_capstyle="round", animated=True)
        segs.append(ln)
    (joints,) = ax.plot([], [], "o", color="#222222", markersize=3.5, animated=True)
    stamp = ax.text(0.01, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=9,
                    family="monospace", animated=True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    w, h = canvas.get_width_height()

    frames: list[Image.Image] = []
    quantizer: _Quantizer | None = None
    for k in range(tf.size):
        canvas.restore_region(background)
        P = pos[k]
        if ghost is not None and ref is not None:
            ghost.set_data(ref[k, :, 0], ref[k, :, 1])
            ax.draw_artist(ghost)
        cart.set_xy((P[0, 0] - cart_w / 2, -cart_h / 2))
        ax.draw_artist(cart)
        for i, ln in enumerate(segs):
            ln.set_data(P[i : i + 2, 0], P[i : i + 2, 1])
            ax.draw_artist(ln)
        joints.set_data(P[:, 0], P[:, 1])
        ax.draw_artist(joints)
        stamp.set_text(f"t = {tf[k]:5.2f} s")
        ax.draw_artist(stamp)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        if quantizer is None:
            quantizer = _Quantizer.from_frame(rgb)
        frames.append(quantizer(rgb))
    out = Path(path)
    ensure_dir(out.parent)
    with atomic_open(out, "wb") as fh:
        frames[0].save(
            fh,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=int(round(1000.0 / fps)),
            loop=0,
            optimize=False,
        )
    return out
