"""Batches of apparatus runs: the same design and scenario under many draws, compiled and in parallel.

Every run of a batch shares the controller tables and the compiled loop of one
:class:`~swingup.simulation.apparatus.Apparatus`; a run differs only in its :class:`RunSpec` (plant
parameters, ``tau``, start state, noise seed). The compiled backend runs several runs per call of
its compiled C, in vector lanes (:mod:`swingup.codegen.lanes`: 8 runs a vector with AVX-512, 4 with
AVX2, 2 elsewhere), each run's numbers exactly those of the run alone; ``lanes=False`` (or a backend
without lanes) makes one call of the compiled step loop a run. No Python runs per step; the compiled
code releases the GIL, so ``workers > 1`` runs in threads of one process. With a Dask
scheduler address the batch is cut into chunks that run on the cluster's workers
(:func:`run_batch_dask`); each worker rebuilds the apparatus from plain data (the controller tables,
the scenario and the plant parameters) and compiles the loop once (cached on disk).

Each run is reduced to a :class:`RunSummary` right away (the full history is not kept), with the
link angles every ``envelope_every`` samples for the envelope figure.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._util.angles import wrap_angle
from .._util.limits import check_budget, format_count
from .._util.parallel import SCHEDULER_SCHEMES as SCHEDULER_SCHEMES  # the address check lives with the backends
from .._util.parallel import check_scheduler_address as check_scheduler_address
from ..codegen.lanes import ISAS
from ..errors import ConfigError
from .apparatus import Apparatus
from .apparatus.loop import RunRecord, loop_spec
from .result import ClosedLoopRun, bounded, judge, window_errors, window_start


def _whole(value: object, what: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < low:
        raise ConfigError(f"{what} must be a whole number >= {low}, got {value!r}")
    return int(value)


def check_runs(runs: object, what: str = "runs") -> int:
    """The number of runs of a batch as an ``int`` (a whole number >= 1), else :class:`ConfigError`
    (``what`` names it in the message)."""
    return _whole(runs, what, 1)


def check_seed(seed: object, what: str = "the seed") -> int:
    """A seed as an ``int`` (a whole number >= 0, as NumPy's generators take), else :class:`ConfigError`
    (``what`` names it in the message)."""
    return _whole(seed, what, 0)


def check_batch_size(
    plant: Any,
    scenario: Any,
    runs: int,
    *,
    n_steps: int,
    n_ctrl: int,
    workers: int = 1,
    envelope_every: int = 10,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> None:
    """Refuse a batch larger than the limits before any run is drawn.

    The memory is what the batch keeps (a :class:`RunSpec` and a :class:`RunSummary` per run, the
    summary holding the link angles every ``envelope_every`` samples) plus one recorded run per
    worker; the work is ``runs`` times the ``n_steps`` steps and the substeps of a run.

    Parameters
    ----------
    plant : System
        The plant model (cart pendulum, without the speed loop).
    scenario : Scenario
    runs : int
    n_steps : int
        Control periods of a run.
    n_ctrl : int
        States of the controller.
    workers : int
        Runs at a time (0: one per CPU).
    envelope_every : int
    max_bytes, max_steps : float, optional
        The limits (default: those in force, :func:`swingup.resource_limits`).
    """
    runs = check_runs(runs)
    n, q = plant.n_states, int(plant.p_sym.numel())
    design_drive = scenario.drive if n_ctrl > n else None
    size = loop_spec(plant, n_ctrl=n_ctrl, drive=scenario.drive, sensors=scenario.sensors, design_drive=design_drive).layout.size
    samples = math.ceil((n_steps + 1) / max(1, int(envelope_every)))
    # measured with tracemalloc: 5.8 KiB per run of the paper's case, 13.7 KiB for the triple
    per_run = 4096 + 200 * (q + n) + 4 * samples * int(plant.angle_mask.sum())
    nexo = 3 * n  # the noise of at most one encoder a state, the velocity jumps and added accelerations
    one_run = max(_run_bytes(n_steps, size, n_ctrl), MAX_LANES * _lane_bytes(n_steps, n, nexo, scenario.sensors.noisy))
    at_once = _workers(workers)
    what = f"the batch ({format_count(runs)} runs of {format_count(n_steps)} steps"
    kept, running = runs * per_run, at_once * one_run
    advice = "lower the workers (the runs at a time, --workers)" if running >= kept else "lower the number of runs"
    check_budget(f"{what}, {at_once} at a time)", kept + running, advice, limit=max_bytes)
    check_budget(
        f"{what} x {scenario.substeps} substeps)",
        float(runs) * n_steps * scenario.substeps,
        "lower the number of runs",
        limit=max_steps,
        kind="work",
    )


def _run_bytes(n_steps: int, size: int, n_ctrl: int) -> float:
    """The arrays of one recorded run (one at a time)."""
    return 8.0 * (n_steps + 1) * (2 * size + 4 * n_ctrl + 8)


def _lane_bytes(n_steps: int, n: int, n_exo: int, noisy: bool) -> float:
    """The arrays of one run in lanes: its states and commands (twice), its noise (twice) when there is noise."""
    return 8.0 * (n_steps + 1) * (2 * (n + 1) + (2 * n_exo if noisy else 0))


def _lane_chunk(apparatus: Apparatus, width: int, runs: int, workers: int) -> int:
    """Runs per call of the lanes: whole vectors, within the memory of a recorded run (at least one vector),
    and at least two calls per worker."""
    lay, n = apparatus.layout, apparatus.plant.n_states
    nexo = apparatus.spec.encoders.n + 2 * n
    budget = _run_bytes(apparatus.n_steps, lay.size, apparatus.n_ctrl)
    per_vector = width * _lane_bytes(apparatus.n_steps, n, nexo, apparatus.sensors.noisy)
    groups = max(1, min(int(budget // per_vector), math.ceil(runs / (2 * workers * width))))
    return groups * width


def _check_batch(apparatus: Apparatus, runs: int, workers: int, envelope_every: int) -> None:
    check_batch_size(
        apparatus.plant, apparatus.scenario, runs, n_steps=apparatus.n_steps, n_ctrl=apparatus.n_ctrl, workers=workers,
        envelope_every=envelope_every, max_bytes=apparatus.max_bytes, max_steps=apparatus.max_steps,
    )


MAX_LANES = max(w for w, _ in ISAS.values())
"""The most runs a vector of the lanes holds (what the memory check of a batch assumes)."""


def noise_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of the measurement noise of run ``index`` of a batch seeded with ``seed``."""
    return np.random.default_rng([int(seed), int(index), 1])


@dataclass(frozen=True)
class RunSpec:
    """What one run of a batch draws.

    Attributes
    ----------
    index : int
        Position in the batch.
    seed : int
        The batch seed; ``(seed, index)`` replays the run.
    params : ndarray (q,)
        Plant parameters.
    tau : float or None
        The drive's time constant (``None``: the drive's own, or a drive without one).
    x0 : ndarray (n,)
        Start state.
    """

    index: int
    seed: int
    params: np.ndarray
    tau: float | None
    x0: np.ndarray


@dataclass(frozen=True)
class RunSummary:
    """The reduced outcome of one run.

    Attributes
    ----------
    index, seed : int
    success : bool
    hit_stop : bool
    failed_at : float
        Time of hitting a track end (NaN if none).
    diverged : bool
    track_use : float
        ``max |x| / track``.
    final_error : ndarray (n,)
        True error at the end (angles wrapped).
    window_error : ndarray (n,)
        Largest absolute error over the criteria's final window.
    score : float
        Largest ``window_error / tolerance`` (``inf`` for a stop or divergence): higher is worse.
    angles : ndarray (E, n_links)
        Link angles every ``envelope_every`` samples.
    max_abs_u : float
    measure : ndarray or None
        What the batch's ``measure`` (:data:`Measure`) made of the run's record (``None`` without one).
    """

    index: int
    seed: int
    success: bool
    hit_stop: bool
    failed_at: float
    diverged: bool
    track_use: float
    final_error: np.ndarray
    window_error: np.ndarray
    score: float
    angles: np.ndarray
    max_abs_u: float
    measure: np.ndarray | None = None


Measure = Callable[[RunRecord], np.ndarray]
"""A reduction of a run's record kept in :attr:`RunSummary.measure` (picklable for a Dask batch: a
module-level function or an instance of a module-level class)."""


def summarise(apparatus: Apparatus, spec: RunSpec, result: ClosedLoopRun, envelope_every: int = 10) -> RunSummary:
    """Reduce a full run of the apparatus to a :class:`RunSummary`."""
    out = result.outcome()
    ang = result.x[::envelope_every][:, result.angle_mask]
    return RunSummary(
        index=spec.index,
        seed=spec.seed,
        success=out.success,
        hit_stop=out.hit_stop,
        failed_at=float("nan") if result.failed_at is None else float(result.failed_at),
        diverged=out.diverged,
        track_use=result.track_use,
        final_error=np.array(result.final_error),
        window_error=np.array(out.window_error),
        score=out.score,
        angles=ang.astype(np.float32),
        max_abs_u=float(np.max(np.abs(result.u))) if not out.diverged else float("inf"),
    )


def _run_one(apparatus: Apparatus, spec: RunSpec, envelope_every: int, measure: Measure | None = None) -> RunSummary:
    ri = apparatus.run_inputs(params=spec.params, tau=spec.tau, x0=spec.x0, rng=noise_rng(spec.seed, spec.index))
    record = apparatus.execute(ri)
    (out,) = _summaries(apparatus, [spec], record.x[None], record.u[None], np.array([record.failed_step]), envelope_every)
    if measure is not None:
        out = replace(out, measure=np.asarray(measure(record)))
    return out


def _run_lanes(apparatus: Apparatus, specs: Sequence[RunSpec], envelope_every: int) -> list[RunSummary]:
    """:func:`_run_one` of several specs in one call of the backend's lanes (the same numbers)."""
    ris = [apparatus.run_inputs(params=s.params, tau=s.tau, x0=s.x0, rng=noise_rng(s.seed, s.index)) for s in specs]
    rec = apparatus.backend.execute_lanes(apparatus, ris)
    return _summaries(apparatus, specs, rec.x, rec.u, rec.failed_step, envelope_every, x_peak=rec.x_peak, u_peak=rec.u_peak)


def _summaries(
    app: Apparatus,
    specs: Sequence[RunSpec],
    x: np.ndarray,
    u: np.ndarray,
    failed_step: np.ndarray,
    envelope_every: int,
    *,
    x_peak: np.ndarray | None = None,
    u_peak: np.ndarray | None = None,
) -> list[RunSummary]:
    """:func:`summarise` of several runs without assembling them: ``x`` (L, M+1, n), ``u`` (L, M, m) and
    ``failed_step`` (L,) of ``L`` runs, reduced across the runs at once (maxima, the window errors,
    :func:`~swingup.simulation.result.window_errors`), then judged one by one
    (:func:`~swingup.simulation.result.judge`). Each run's numbers are those of the run alone.
    ``x_peak`` (L, n) and ``u_peak`` (L, m), the largest magnitudes (NaN for a NaN), where the
    backend kept them; otherwise they are found here."""
    plant = app.plant
    n = plant.n_states
    crit = app.scenario.criteria
    t = app.t
    k0 = window_start(t, crit, app.dt)
    x_end = app.controller.x_ref[-1, :n]
    peak_x = np.max(np.abs(x), axis=1) if x_peak is None else x_peak  # (L, n): a NaN stays NaN
    peak_u = np.max(np.abs(u), axis=(1, 2)) if u_peak is None else np.max(u_peak, axis=1)
    we = window_errors(t[k0:], x[:, k0:], x_end, plant.states, crit, app.dt)
    pos = plant.states_of_kind("position")  # what the track bounds: the cart's x
    track_use = np.max(peak_x[:, pos], axis=1) / app.track if pos and np.isfinite(app.track) else np.zeros(len(specs))
    with np.errstate(over="ignore", invalid="ignore"):
        ang32 = x[:, ::envelope_every][:, :, plant.angle_mask].astype(np.float32)
    e_last = x[:, -1] - x_end  # the final error to the reference's end state
    e_last[:, plant.angle_mask] = wrap_angle(e_last[:, plant.angle_mask])
    out = []
    for i, spec in enumerate(specs):
        diverged = not (bounded(peak_u[i]) and bounded(peak_x[i]))  # bounded everywhere: the largest magnitudes are
        hit = int(failed_step[i]) != 0
        failed_at = float(t[int(failed_step[i])]) if hit else None
        res = judge(
            t=t[k0:], x=x[i, k0:], x_end=x_end, states=plant.states, criteria=crit, diverged=diverged,
            horizon=app.controller.horizon, failed_at=failed_at, dt=app.dt, window_error=we[i],
        )
        out.append(
            RunSummary(
                index=spec.index,
                seed=spec.seed,
                success=res.success,
                hit_stop=res.hit_stop,
                failed_at=float("nan") if failed_at is None else failed_at,
                diverged=res.diverged,
                track_use=float(track_use[i]),
                final_error=e_last[i],
                window_error=np.array(res.window_error),
                score=res.score,
                angles=ang32[i],
                max_abs_u=float(peak_u[i]) if not res.diverged else float("inf"),
            )
        )
    return out


def _chunks(items: Sequence[Any], size: int) -> list[Sequence[Any]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def run_batch(
    apparatus: Apparatus,
    specs: Sequence[RunSpec],
    *,
    workers: int = 1,
    progress: Callable[[int], object] | None = None,
    envelope_every: int = 10,
    lanes: bool = True,
    measure: Measure | None = None,
) -> list[RunSummary]:
    """Run every spec on the apparatus and summarise each run.

    Parameters
    ----------
    apparatus : Apparatus
    specs : sequence of RunSpec
    workers : int
        Threads (the compiled loop runs without the GIL); 0 means one per CPU.
    progress : callable, optional
        Called with the number of runs just finished (e.g. ``tqdm.update``).
    envelope_every : int
        Keep the link angles every this many samples.
    lanes : bool
        Run several runs per call where the backend can (:meth:`PlantBackend.execute_lanes`: the
        compiled backend's vector lanes, every run's numbers those of a run alone); ``False`` runs
        one at a time.
    measure : callable, optional
        A reduction of each run's record, kept in :attr:`RunSummary.measure`; a batch with a measure
        runs one run at a time (the lanes keep only the states and commands of their runs).

    Returns
    -------
    list of RunSummary
        In the order of ``specs`` (the results do not depend on ``workers`` nor ``lanes``).
    """
    workers = _workers(workers)
    if envelope_every < 1:
        raise ConfigError(f"envelope_every must be >= 1, got {envelope_every}")
    specs = list(specs)
    _check_batch(apparatus, max(1, len(specs)), workers, envelope_every)
    # a measure reads the whole record of a run (the drive's states among them), which lanes do not keep
    width = apparatus.backend.lane_width(apparatus) if lanes and measure is None and len(specs) > 1 else 0
    one_chunk = max(1, min(50, math.ceil(len(specs) / max(1, 4 * workers))))
    chunk = _lane_chunk(apparatus, width, len(specs), workers) if width else one_chunk

    def work(part: Sequence[RunSpec]) -> list[RunSummary]:
        out = (
            _run_lanes(apparatus, part, envelope_every) if width else [_run_one(apparatus, s, envelope_every, measure) for s in part]
        )
        if progress is not None:
            progress(len(part))
        return out

    parts = _chunks(specs, chunk)
    if workers == 1 or len(parts) == 1:
        return [r for part in parts for r in work(part)]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(work, parts))
    return [r for part in results for r in part]


def _workers(workers: int) -> int:
    w = int(workers)
    if w < 0:
        raise ConfigError(f"workers must be >= 0, got {workers}")
    return w if w > 0 else (os.cpu_count() or 1)


# ------------------------------------------------------------------------------------------- dask


@dataclass(frozen=True)
class _ApparatusSpec:
    """Plain data that rebuilds an apparatus on a Dask worker."""

    family: str
    params_json: str
    controller: Any
    scenario: Any
    track: float | None
    t_end: float
    dt: float
    max_bytes: float
    max_steps: float


def _apparatus_from_spec(spec: _ApparatusSpec) -> Apparatus:
    import json

    from ..models.families import get_family

    plant = get_family(spec.family).from_params(json.loads(spec.params_json))
    return Apparatus(
        plant, spec.controller, spec.scenario, track=spec.track, t_end=spec.t_end, dt=spec.dt,
        max_bytes=spec.max_bytes, max_steps=spec.max_steps,
    )


_WORKER_CACHE: dict[str, Any] = {}


def _dask_chunk(spec: _ApparatusSpec, runs: Sequence[RunSpec], envelope_every: int, measure: Measure | None = None) -> list[RunSummary]:
    if _WORKER_CACHE.get("spec") is not spec:  # one apparatus per scattered spec on this worker
        _WORKER_CACHE["app"] = _apparatus_from_spec(spec)
        _WORKER_CACHE["spec"] = spec
    app: Apparatus = _WORKER_CACHE["app"]
    if measure is None and len(runs) > 1 and app.backend.lane_width(app):
        return _run_lanes(app, runs, envelope_every)
    return [_run_one(app, s, envelope_every, measure) for s in runs]


def run_batch_dask(
    apparatus: Apparatus,
    specs: Sequence[RunSpec],
    address: str,
    *,
    chunk: int = 50,
    progress: Callable[[int], object] | None = None,
    envelope_every: int = 10,
    client: Any = None,
    measure: Measure | None = None,
) -> list[RunSummary]:
    """Run a batch on a Dask distributed cluster (``pip install swingup[dask]``).

    Parameters
    ----------
    apparatus : Apparatus
        Its plant must be of a registered family (the workers rebuild it from its parameters,
        :meth:`~swingup.models.families.Family.from_params`).
    specs : sequence of RunSpec
    address : str
        Scheduler address (``tcp://host:8786``, see :func:`check_scheduler_address`); ``"local"``
        starts an in-process cluster.
    chunk : int
        Runs per task.
    progress : callable, optional
    envelope_every : int
    client : dask.distributed.Client, optional
        Use this client instead of connecting to ``address``.
    measure : callable, optional
        As in :func:`run_batch` (it is sent to the workers: it must pickle).

    Returns
    -------
    list of RunSummary
        In the order of ``specs``.

    Raises
    ------
    ConfigError
        For a malformed address, when Dask is not installed or the scheduler cannot be reached.
    ResourceLimitError
        For a batch larger than the limits (:func:`check_batch_size`).
    """
    if client is None:
        address = check_scheduler_address(address)
    specs = list(specs)
    _check_batch(apparatus, max(1, len(specs)), 1, envelope_every)
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise ConfigError("Dask is not installed: pip install 'swingup[dask]'") from None
    from ..models.families import family_of

    family = family_of(apparatus.design_plant)
    if family is None:
        raise ConfigError(
            f"a Dask batch rebuilds the plant on the workers from its family's parameters; {apparatus.design_plant.name!r} is of no "
            "registered family (run it locally, or register its family: swingup.models.families.register_family)"
        )
    spec = _ApparatusSpec(
        family=family.name,
        params_json=apparatus.design_plant.params_json(),
        controller=apparatus.controller,
        scenario=apparatus.scenario,
        track=None if not math.isfinite(apparatus.track) else apparatus.track,
        t_end=apparatus.t_end,
        dt=apparatus.dt,
        max_bytes=apparatus.max_bytes,  # the workers keep the limits of this batch
        max_steps=apparatus.max_steps,
    )
    own = client is None
    cluster = None
    if own:
        try:
            if address == "local":
                cluster = LocalCluster(n_workers=1, threads_per_worker=os.cpu_count() or 1, processes=False, dashboard_address=None)
                client = Client(cluster)
            else:
                client = Client(address, timeout="10s")
        except OSError as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
    try:
        parts = _chunks(specs, max(1, int(chunk)))
        fspec = client.scatter(spec, broadcast=True)
        futures = [client.submit(_dask_chunk, fspec, part, envelope_every, measure, pure=False) for part in parts]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[list[RunSummary] | None] = [None] * len(futures)
        for fut in as_completed(futures):
            out = fut.result()
            results[index[fut.key]] = out
            if progress is not None:
                progress(len(out))
        return [r for part in results if part is not None for r in part]
    finally:
        if own and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
