"""The compiled Riccati sweep (swingup.codegen.riccati): its instruction-set paths against the
portable one, against the VM sweep, the Jacobians in lanes and point by point, its code size."""

from __future__ import annotations

import os
import stat

import casadi as ca
import numpy as np
import pytest

from swingup.codegen import compiler_available
from swingup.codegen import riccati as kr
from swingup.errors import ShapeError
from swingup.lqr import equilibrium_lqr
from swingup.lqr import riccati as lr
from swingup.models import Link, cart_pendulum, paper_pendulum

pytestmark = pytest.mark.skipif(not compiler_available(), reason="needs a C compiler")

PAPER_Q = np.diag([10.0, 10.0, 50.0, 180.0])


def _sweep(system, reference, monkeypatch=None, *, lanes: bool = True, compiled: bool = True) -> lr.RiccatiSweep:
    """A sweep on a fresh kernel (never the model's shared one)."""
    for name in ("riccati_sweep", "riccati_source"):
        system._kernels.pop(name, None)
    if monkeypatch is not None and not lanes:
        monkeypatch.setattr(kr, "_lane_source", lambda ab: None)
    if monkeypatch is not None and not compiled:
        monkeypatch.setattr(kr.RiccatiKernel, "build", classmethod(lambda cls, *a: None))
    t = np.linspace(0.0, reference.horizon, 201)
    sweep = lr.RiccatiSweep(system, reference, t, max_step=5e-4, p=system.param_values)
    for name in ("riccati_sweep", "riccati_source"):
        system._kernels.pop(name, None)
    return sweep


def _double_and_reference():
    """A double pendulum (6 states: the hand-written sweep) along a smooth swing that ends at rest."""
    from swingup.trajectory import SampledReference

    system = cart_pendulum([Link.rod(0.3, m=0.2, d=1e-3)] * 2)  # a chain: sparse A, sines and cosines
    t = np.linspace(0.0, 1.0, 41)
    X = np.zeros((t.size, system.n_states))
    X[:, 0] = 0.3 * np.sin(2 * t)
    X[:, 1] = -0.2 * np.cos(3 * t)
    X[:, 3] = 0.6 * np.cos(2 * t)
    X[:, 4] = 0.1 * t
    return system, SampledReference(t, X, 0.5 * np.sin(5 * t)[:, None])


def _weights(system):
    n = system.n_states
    S = equilibrium_lqr(system, np.zeros(n), np.zeros(system.n_inputs), np.eye(n), np.eye(1)).S
    return S, np.diag(np.linspace(1.0, 5.0, n)), np.array([[0.7]])


def test_every_instruction_set_matches_the_portable_path() -> None:
    system, ref = _double_and_reference()
    sweep = _sweep(system, ref)
    assert sweep.hand_written
    S, Q, Rinv = _weights(system)
    portable = sweep.solve(S, Q, Rinv, isa=0)
    np.testing.assert_array_equal(portable, portable.transpose(0, 2, 1))  # symmetric bit for bit
    assert np.all(np.isfinite(portable)) and np.max(np.abs(portable - S)) > 1e-3  # P moved away from S
    for isa in range(sweep._kernel.best_isa + 1):
        P = sweep.solve(S, Q, Rinv, isa=isa)
        np.testing.assert_array_equal(P, P.transpose(0, 2, 1))
        np.testing.assert_allclose(P, portable, rtol=1e-12, atol=1e-12 * np.max(np.abs(portable)))
    np.testing.assert_array_equal(sweep.solve(S, Q, Rinv), sweep.solve(S, Q, Rinv, isa=sweep._kernel.best_isa))


def test_unknown_instruction_set_is_refused() -> None:
    system, ref = _double_and_reference()
    sweep = _sweep(system, ref)
    S, Q, Rinv = _weights(system)
    with pytest.raises(ShapeError, match="isa must be in 0"):
        sweep.solve(S, Q, Rinv, isa=3)


def test_compiled_sweep_matches_the_casadi_step(monkeypatch) -> None:
    system, ref = _double_and_reference()
    S, Q, Rinv = _weights(system)
    compiled = _sweep(system, ref).solve(S, Q, Rinv)
    with monkeypatch.context() as mp:
        point = _sweep(system, ref, mp, lanes=False)
        assert point.hand_written and not point._kernel.lanes
        by_point = point.solve(S, Q, Rinv)
    with monkeypatch.context() as mp:
        vm = _sweep(system, ref, mp, compiled=False)
        assert not vm.hand_written
        by_vm = vm.solve(S, Q, Rinv)
    scale = np.max(np.abs(by_vm))
    np.testing.assert_allclose(compiled, by_vm, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(by_point, by_vm, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_array_equal(by_point, compiled)  # the same arithmetic, lane by lane or point by point


def test_jacobians_in_lanes_only_for_plain_arithmetic() -> None:
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 1)
    plain = ca.Function("plain", [x, u, p], [ca.vertcat(ca.sin(x[0]) * p, x[1] ** 2), u * ca.cos(x[1])])
    assert kr._lane_source(plain) is not None
    branchy = ca.Function("branchy", [x, u, p], [ca.vertcat(ca.if_else(x[0] > 0, x[1], -x[1]), x[0]), u])
    assert kr._lane_source(branchy) is None


def test_code_of_the_sweep_does_not_grow_with_the_model() -> None:
    sizes = []
    for n_links in (1, 3, 5):
        system = cart_pendulum([Link.rod(0.25, m=0.1)] * n_links)
        ab, sp_a, sp_b = lr._jacobian_nonzeros(system)
        src, lanes = kr._source(ab, "swr_size", sp_a, sp_b)
        assert lanes
        sweep_part = src[src.index("typedef long long sw_int;") :]  # after the generated Jacobians
        sizes.append(len(sweep_part.replace(ab.name(), "AB")))
    assert sizes[0] == sizes[1] == sizes[2]


def test_compiled_sweep_is_kept_like_every_cached_library(tmp_path, monkeypatch) -> None:
    from swingup.codegen import cache

    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "c"))
    system, ref = _double_and_reference()
    assert _sweep(system, ref).hand_written
    libs = [f for f in cache.cache_dir().iterdir() if f.name.startswith("swr_") and f.suffix == ".so"]
    assert len(libs) == 1
    assert stat.S_IMODE(os.stat(libs[0]).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(cache.cache_dir()).st_mode) == 0o700
    assert (libs[0].parent / (libs[0].name + ".json")).is_file()


def test_sweep_built_in_the_background_is_the_one_loaded(tmp_path, monkeypatch) -> None:
    from swingup.codegen import cache

    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "c"))
    system, ref = _double_and_reference()
    futs = lr.prepare_sweep(system)
    assert len(futs) == 2  # the sweep (its library also gives the default step's Jacobians) and the gains' loop
    lib, gains = (f.result(timeout=120) for f in futs)
    assert lib is not None and lib.parent == cache.cache_dir() and lib.name.startswith("swr_")
    assert gains is not None and gains.parent == cache.cache_dir() and gains.name.startswith("swl_")
    files = []
    for built_lib in (lib, gains):
        record = built_lib.parent / (built_lib.name + ".json")
        assert record.is_file() and stat.S_IMODE(os.stat(built_lib).st_mode) == 0o600
        files += [built_lib.name, record.name]
    built = {p: p.stat().st_mtime_ns for p in (lib, gains)}
    g = lr.tvlqr(system, ref, np.eye(system.n_states), 1.0, S=np.eye(system.n_states), max_step=1e-3)
    assert lr.RiccatiSweep(system, ref, g.t, max_step=1e-3, p=system.param_values).hand_written
    assert {p: p.stat().st_mtime_ns for p in (lib, gains)} == built  # loaded from the cache, not built again
    assert sorted(f.name for f in cache.cache_dir().iterdir()) == sorted(files)


def test_libraries_built_in_background_threads_are_each_cached(tmp_path, monkeypatch) -> None:
    from swingup.codegen import cache

    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "c"))
    futs = [cache.compile_in_background(f"int f{i}(void) {{ return {i}; }}\n", f"bg{i}") for i in range(3)]
    libs = [f.result(timeout=120) for f in futs]
    assert all(lib is not None and lib.is_file() for lib in libs)
    assert len({lib.name for lib in libs}) == 3


def test_small_models_run_casadis_unrolled_step(paper_trajectory, tmp_path, monkeypatch) -> None:
    """Below C_SWEEP_MIN_STATES the sweep is CasADi's step in its loop; prepare_sweep builds that
    loop's library and the gains' in the background, and the TV-LQR loads both from the cache."""
    from swingup.codegen import cache

    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "c"))
    system = paper_pendulum()
    assert system.n_states < lr.C_SWEEP_MIN_STATES
    libs = [f.result(timeout=120) for f in lr.prepare_sweep(system)]
    assert len(libs) == 3 and all(lib is not None and lib.name.startswith("swl_") for lib in libs)  # sweep, Jacobians, gains
    built = {lib: lib.stat().st_mtime_ns for lib in libs}
    sweep = _sweep(system, paper_trajectory.reference)
    assert not sweep.hand_written and sweep._loop.compiled
    lr.tvlqr(system, paper_trajectory.reference, PAPER_Q, 1.0)
    assert system.kernel("riccati_jac", lambda: None).compiled  # the default step's Jacobians, compiled
    assert {lib: lib.stat().st_mtime_ns for lib in libs} == built
    assert len([f for f in cache.cache_dir().iterdir() if f.suffix == ".so"]) == 3


@pytest.mark.parametrize("lanes", [True, False])
def test_compiled_jacobians_at_many_points_are_the_models(monkeypatch, lanes: bool) -> None:
    """The sweep library's Jacobians at many points (in lanes, or point by point) are bit for bit
    those of System.linearize_many, for a number of points that is not a multiple of the lanes."""
    system, ref = _double_and_reference()
    for name in ("riccati_sweep", "riccati_source"):
        system._kernels.pop(name, None)
    if not lanes:
        monkeypatch.setattr(kr, "_lane_source", lambda ab: None)
    kernel, _ = lr._sweep_kernel(system)
    assert kernel is not None and kernel.lanes == lanes
    X, U = ref.evaluate(np.linspace(0.0, 1.0, 3 * kr.LANE + 5))
    A, B = kernel.jacobians(X, U, system.param_values)
    A0, B0 = system.linearize_many(X, U)
    np.testing.assert_array_equal(A, A0)
    np.testing.assert_array_equal(B, B0)
    assert kernel.jacobians(X[:0], U[:0], system.param_values)[0].shape == (0, system.n_states, system.n_states)
    with pytest.raises(ShapeError, match="X must have shape"):
        kernel.jacobians(X[:, :3], U, system.param_values)
    # the default step from them: that of the Jacobians from CasADi
    from swingup.lqr.riccati import MAX_STEP_CAP, _max_step_at, largest_spectral_radius

    rho = largest_spectral_radius(A0)
    system._kernels["riccati_sweep"] = (kernel, None)
    assert _max_step_at(system, X, U, None, MAX_STEP_CAP) == min(MAX_STEP_CAP, lr.STEP_TIMES_RHO / rho)
    system._kernels.pop("riccati_sweep")


def test_solve_case_starts_the_tv_lqr_and_closed_loop_builds_first(monkeypatch) -> None:
    """solve_case hands the sweep's and the closed loop's libraries to the compiler before it solves;
    the closed loop's is the one Design.simulate loads (the same step function, so the same library)."""
    from swingup.pipeline import core, get_case
    from swingup.simulation.ideal import closed_loop_step_function

    case = get_case("triple")
    seen: list[str] = []
    monkeypatch.setattr(core, "prepare_sweep", lambda system: seen.append(f"sweep {system.name}"))
    monkeypatch.setattr(core, "prepare_loop", lambda step: seen.append(step.name()))

    def solved(*args, **kwargs):
        seen.append("solve")
        return "trajectory"

    monkeypatch.setattr(core, "solve_robust", solved)
    assert core.solve_case(case) == "trajectory"
    assert seen == [f"sweep {case.system.name}", closed_loop_step_function(case.system).name(), "solve"]


def test_the_sweep_has_the_same_bits_at_o2_and_at_its_o3(monkeypatch) -> None:
    """From 8 states on the library is built with -O3 (faster), below with -O2; IEEE arithmetic
    without contraction either way, so a 3-link chain's P is the same to the last bit at -O2, on
    every instruction-set path."""
    from swingup.trajectory import SampledReference

    assert (kr.sweep_opt(6), kr.sweep_opt(8), kr.sweep_opt(12)) == ("-O2", "-O3", "-O3")
    system = cart_pendulum([Link.rod(0.25, m=0.1, d=1e-4)] * 3)
    t = np.linspace(0.0, 0.5, 21)
    X = np.zeros((t.size, system.n_states))
    X[:, 0], X[:, 2] = 0.2 * np.sin(3 * t), -0.1 * np.cos(2 * t)
    ref = SampledReference(t, X, 0.3 * np.sin(4 * t)[:, None])
    S, Q, Rinv = _weights(system)
    o3 = _sweep(system, ref)
    with monkeypatch.context() as mp:
        mp.setattr(kr, "OPT", "-O2")
        o2 = _sweep(system, ref)
    for isa in range(o3._kernel.best_isa + 1):
        np.testing.assert_array_equal(o3.solve(S, Q, Rinv, isa=isa), o2.solve(S, Q, Rinv, isa=isa))


def test_the_tvlqr_after_prepare_sweep_builds_no_function_and_no_c_again(paper_trajectory, monkeypatch) -> None:
    """prepare_sweep keeps the symbolic step functions with the model and the step loops' C by
    function, so the TV-LQR's first call (in ``swingup run``, after the trajectory) only loads the
    libraries: no CasADi function of the sweep is built again and no C is generated again; a new
    function of the same name gets its own C."""
    from swingup.codegen import steploop

    system = paper_pendulum()
    for f in lr.prepare_sweep(system):
        f.result(timeout=120)
    built: list[str] = []
    generated: list[str] = []
    for name in ("_rk4_carry_step", "_state_jacobian_function", "_gain_function"):
        real = getattr(lr, name)
        monkeypatch.setattr(lr, name, lambda s, real=real, name=name: built.append(name) or real(s))
    real_cg = steploop.ca.CodeGenerator
    monkeypatch.setattr(steploop.ca, "CodeGenerator", lambda *a: generated.append(a[0]) or real_cg(*a))
    g = lr.tvlqr(system, paper_trajectory.reference, PAPER_Q, 1.0)
    assert built == [] and generated == []
    np.testing.assert_array_equal(g.K, lr.tvlqr(paper_pendulum(), paper_trajectory.reference, PAPER_Q, 1.0).K)
    generated.clear()
    z = ca.SX.sym("z")
    funs = [ca.Function("same_name", [z], [k * z]) for k in (1.0, 2.0)]
    sources = [steploop._loop_source(f, "p")[0] for f in funs]  # two functions, one name: two sources
    assert len(generated) == 2 and sources[0] != sources[1]
    assert steploop._loop_source(funs[0], "p")[0] == sources[0] and len(generated) == 2  # kept
