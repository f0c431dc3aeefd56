"""Tests of the tuning problem's loop model (design/mfc_tune.py)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from servoforge.design import mfc
from servoforge.design.mfc import analysis as mfc_analysis
from servoforge.design.mfc import tuning as mfc_tune
from servoforge.models.paramset import load_preset

TS = 125e-6


@pytest.fixture(scope="module")
def setup():
    ps = load_preset("thesis-2link")
    d = mfc.design_mfc(ps)
    return ps, d, mfc_tune.LoopModels(d, ps, TS)


@pytest.mark.parametrize("f4", [(6.0, 7.0, 100.0, 100.0), (1.5, 3.0, 20.0, 40.0)])
@pytest.mark.parametrize("err", [(0.0, 0.0), (0.2, -0.1)])
def test_feedback_block_is_the_real_loop(setup, f4, err):
    """The symbolic block equals the real controller's linearized loop, entry by entry."""
    ps, d0, models = setup
    d = mfc_tune.replace_freqs(d0, f4)
    ctrl = mfc.discrete_controller(d, TS, delay=1)
    full = mfc_analysis.closed_loop_matrix(mfc_analysis.scaled_plant(ps, *err), ctrl)
    idx = mfc_tune.fb_indices()
    A = models.A((err[0], err[0], err[1], err[1]), f4)
    # 1e-12 of the largest entry (~1e5): round-off of the two constructions only
    assert_allclose(A, full[np.ix_(idx, idx)], rtol=0, atol=1e-12 * np.abs(full).max())
    # block triangular: nothing of the feedback block drives the FF block
    other = [k for k in range(full.shape[0]) if k not in idx]
    assert np.abs(full[np.ix_(other, idx)]).max() == 0.0
    # the symbolic Function agrees with the patched numeric one
    fl = models.loop((0.0, 0.0, 0.0, 0.0))
    An = np.array(ca.Function("a", [fl.f], [fl.A])(f4))
    assert_allclose(models.A((0.0, 0.0, 0.0, 0.0), f4), An, rtol=0, atol=0)


def test_feedback_block_does_not_depend_on_the_pd_rate_reference(setup):
    """With ``[gains] pd_rate_copy = 1`` (tune's default) the real loop's feedback block, the
    one the noise and the margins are computed on, is the tuner's unchanged (the FF copy
    never sees the encoders), while the tracking rows do change."""
    from dataclasses import replace

    ps, d0, models = setup
    f4 = (2.1, 2.5, 6.8, 5.6)
    pc = ps.replace(gains=replace(ps.gains, pd_rate_copy=1.0))
    dc = mfc_tune.replace_freqs(mfc.design_mfc(pc), f4)
    full = mfc_analysis.closed_loop_matrix(ps, mfc.discrete_controller(dc, TS, delay=1))
    idx = mfc_tune.fb_indices()
    A = models.A((0.0, 0.0, 0.0, 0.0), f4)
    assert_allclose(A, full[np.ix_(idx, idx)], rtol=0, atol=1e-12 * np.abs(full).max())
    other = [k for k in range(full.shape[0]) if k not in idx]
    assert np.abs(full[np.ix_(other, idx)]).max() == 0.0
    plain = mfc_analysis.closed_loop_matrix(
        ps, mfc.discrete_controller(mfc_tune.replace_freqs(d0, f4), TS, delay=1)
    )
    assert np.abs(plain - full).max() > 0.0  # the PD rows read another state


def test_spring_error_boundary(setup):
    """Issue 18: the default sampled loop is stable up to +21.2 % K_c (both links)."""
    _, d, models = setup
    f4 = (d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB)
    assert mfc_tune.scan_decay(models, f4, [(0.21, 0.21, 0.0, 0.0)])[0] > 0
    assert mfc_tune.scan_decay(models, f4, [(0.22, 0.22, 0.0, 0.0)])[0] < 0


def test_noise_lyapunov_matches_simulation(setup):
    """Lyapunov std vs a seeded simulation through the controller's own measurement path."""
    ps, d, models = setup
    Q = mfc_tune.quantization_cov(ps)
    r = mfc_tune.noise_check(models, (d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB), Q, max_se=0.02)
    # 5 % + 3 sampling errors (2 % each at this length)
    assert_allclose(r.predicted, r.simulated, rtol=0.05 + 3 * 0.02)
    # the nonlinear figures at rest: std 0.017 / 0.030 N m (2 digits printed)
    assert_allclose(r.predicted, [0.017, 0.030], rtol=0.03)


def test_noise_input_is_the_measurement_jacobian(setup):
    """The tuner's Bq equals d(next state)/d(theta_m) of the real controller."""
    _, d, models = setup
    f4 = (d.L.f_gFB, d.U.f_gFB, d.L.f_gOB, d.U.f_gOB)
    _, Bq, _ = models.AB((0.0, 0.0, 0.0, 0.0), f4)
    Bm = mfc_tune.measurement_input(d, TS)
    # relative round-off of the gains (~1e5 entries)
    assert_allclose(Bq, Bm, rtol=0, atol=1e-10 * np.abs(Bm).max())


def test_bench_smoke_prints_both(capsys):
    """The benchmark script runs both optimizers (tiny budgets) and prints the comparison."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_tune.py"
    spec = importlib.util.spec_from_file_location("sf_bench_tune", path)
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench
    spec.loader.exec_module(bench)
    assert bench.main(["--smoke"]) == 0
    out = capsys.readouterr().out
    assert "tune (IPOPT)" in out and "Nelder-Mead" in out and "time ratio" in out


def test_cli_refuses_a_file_as_out_before_any_work(tmp_path, capsys):
    """A user error (--out is a file) exits 2 with the path, nothing written."""
    from servoforge.cli import main

    f = tmp_path / "x.txt"
    f.write_text("mine")
    assert main(["tune", "--out", str(f), "--quiet"]) == 2
    assert "x.txt" in capsys.readouterr().err
    assert f.read_text() == "mine"


def test_tuned_preset_meets_the_hard_stability_target(setup):
    """The shipped tuned set: every +-30 % grid point and per-link vertex decays >= 0.9 1/s."""
    _, _, models = setup
    g = load_preset("thesis-2link-tuned").gains
    f4 = (g.f_gLFB, g.f_gUFB, g.f_gLOB, g.f_gUOB)
    pts = mfc_tune.grid_points(0.3, 13) + mfc_tune.link_vertices(0.3)
    # margin 1 1/s, rounded to 4 digits; 0.9 leaves room for the rounding only
    assert mfc_tune.scan_decay(models, f4, pts).min() > 0.9


@pytest.mark.parametrize(
    "f", [(12.0, 12.0, 2.0, 2.5, 9.0, 6.0), (8.0, 19.0, 6.0, 7.0, 100.0, 100.0)]
)
def test_tracking_block_is_the_real_loop(setup, f):
    """The tracking block driven by the FF model's signals reproduces the real controller's
    full linearized loop on the Sec. 3.5 move, state by state (FB, OB frequencies ``f``)."""
    from servoforge.design.mfc.simulation import spot_weld_command

    ps, d0, _ = setup
    d = mfc_tune.design_with(d0, f_ff=f[:2], f_fb=f[2:4], f_ob=f[4:])
    A, Br, _ = mfc_tune.full_loop(ps, d, TS)
    idx = mfc_tune.tr_indices()
    tl = mfc_tune.controller_tracking_loop(ps, d0, TS)
    At, Bt = (np.array(v) for v in ca.Function("t", [tl.f], [tl.A, tl.B])(f[2:]))
    # round-off of the two constructions (entries up to ~1e2)
    assert_allclose(At, A[np.ix_(idx, idx)], rtol=0, atol=1e-12 * np.abs(A).max())
    # the inputs come from a loop built at other FB/OB frequencies (d0's): block triangular
    mi = mfc_tune.move_inputs(ps, d0, f[:2], duration=0.1)
    rr = spot_weld_command(ps, duration=0.1 + 2 * TS).theta - np.array(d.pose)
    x, z, worst = np.zeros(A.shape[0]), np.zeros(mfc_tune.N_TR), 0.0
    for k in range(mi.w.shape[0]):
        x = A @ x + Br @ rr[k]
        z = At @ z + Bt @ mi.w[k, :, 0]
        worst = max(worst, float(np.abs(x[idx] - z).max()))
    # 800 ticks of round-off on states up to ~1e2 rad/s
    assert worst < 1e-9 * max(1.0, np.abs(x).max())


def test_tracking_response_jacobian(setup):
    """The forward-sensitivity Jacobian equals central differences (all six frequencies)."""
    ps, d, _ = setup
    pb = mfc_tune.make_problem(ps, mfc_tune.TuneOptions(track_duration=0.1, settle_window=0.01))
    mi = pb.move_inputs([12.0, 12.0])
    tr = mfc_tune.TrackingResponse(pb.tloop, mi)
    f6 = np.array([2.0, 2.5, 9.0, 6.0, 12.3, 11.8])
    _, J = tr.evaluate(f6, jac=True)
    for q in range(6):
        h = 1e-6 * f6[q]
        fp, fm = f6.copy(), f6.copy()
        fp[q] += h
        fm[q] -= h
        fd = (tr.evaluate(fp)[0] - tr.evaluate(fm)[0]) / (2 * h)
        # central differences: truncation ~h^2 and round-off ~1e-16/h of the outputs
        assert_allclose(J[:, q], fd, rtol=0, atol=1e-5 * np.abs(J[:, q]).max())


def test_tracking_constraint_predicts_the_nonlinear_final_error(setup):
    """The NLP's full-loop tracking model against the nonlinear plant with quantization: the
    load-angle errors at the end of the codegen SIL's 0.6 s run (the gate's criterion), for
    a slow-observer set whose error is large (~3e-3 rad: far above the 4.8e-5 rad quantum)."""
    from dataclasses import replace

    from servoforge.design.mfc.simulation import SimOptions, run_case

    ps, _, _ = setup
    f = (12.32, 12.41, 2.124, 2.526, 6.81, 5.631)
    g = replace(ps.gains, **dict(zip(mfc_tune.FREQ_NAMES, f, strict=True)))
    pf = ps.replace(gains=g)
    res = run_case("nominal", ps=pf, opts=replace(SimOptions(), duration=0.6), own_runs=False)
    nl = np.abs(res.both.theta_a[-1] - res.both.ref[-1])
    pb = mfc_tune.make_problem(ps, mfc_tune.TuneOptions())
    mi = pb.move_inputs(f[:2])
    y, _ = mfc_tune.TrackingResponse(pb.tloop, mi).evaluate(np.r_[f[2:], f[:2]])
    lin = np.abs(y.reshape(-1, 6, order="F")[-1, :2] - mi.ref[-1, :, 0])
    # the gate's figure (max over L/U): the frozen-pose linearization and quantization, 5 %
    assert_allclose(lin.max(), nl.max(), rtol=0.05)
    # per link 30 %: link U's end error also carries the change of M and gravity over the
    # 0.15 rad move of link L, which the loop linearized at the pose freezes (measured 26 %)
    assert_allclose(lin, nl, rtol=0.30)


def test_disturbance_callback_is_the_casadi_recursion(setup):
    """The numpy disturbance response (values and Jacobian) equals the CasADi ``mapaccum``
    twin of the same recursion, differentiated by CasADi."""
    ps, d, _ = setup
    pb = mfc_tune.make_problem(ps, mfc_tune.TuneOptions())
    fl = mfc_tune.feedback_loop(d, mfc_tune.plant_vertex(ps, d.pose, TS), TS)
    cb = mfc_tune.DisturbanceResponse(fl, pb.dc)
    f4 = np.array([2.1, 2.5, 6.8, 5.6])
    y, J = cb.evaluate(f4, jac=True)
    yr = np.array(pb.dist(f4))
    x = ca.MX.sym("x", 4)
    Jr = np.array(ca.Function("j", [x], [ca.jacobian(ca.vec(pb.dist(x)), x)])(f4))
    # the same arithmetic in two orders: round-off of 400 steps
    assert_allclose(y, yr.ravel(order="F"), rtol=0, atol=1e-12 * np.abs(yr).max())
    assert_allclose(J, Jr, rtol=0, atol=1e-12 * np.abs(Jr).max())


def test_pd_rate_reference_is_the_one_the_parameter_set_asks_for(setup):
    """``[gains] pd_rate_copy``: absent, the controller's rate error is Eq. 3.76's
    ``theta_mFF' - theta_m'-hat``; 1, the FF-copy observer's estimate replaces
    ``theta_mFF'``. The tuner's entry-by-entry match with the real loop tells them apart."""
    from dataclasses import replace

    from servoforge.models.errors import ParameterError

    ps, d, _ = setup
    assert mfc_tune.controller_tracking_loop(ps, d, TS).rate_from_copy is False
    pc = ps.replace(gains=replace(ps.gains, pd_rate_copy=1.0))
    dc = mfc.design_mfc(pc)
    assert dc.pd_rate_copy is True
    assert mfc_tune.controller_tracking_loop(pc, dc, TS).rate_from_copy is True
    with pytest.raises(ParameterError, match="must be 0 or 1"):
        replace(ps.gains, pd_rate_copy=0.5)


def test_tuned_preset_passes_the_codegen_gate(tmp_path, capsys):
    """Issue 18's Done-when: ``codegen --params`` of the shipped tuned set exits 0, VERIFIED
    (final tracking error <= 1e-4 rad, no saturation, its own T_noise_max, ...)."""
    import json

    from servoforge.cli import main
    from servoforge.models.paramset import preset_path

    out = tmp_path / "pkg"
    rc = main(["codegen", "--params", str(preset_path("thesis-2link-tuned")), "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    m = json.loads((out / "verification.json").read_text())
    assert m["verified"] is True
    assert (out / "README.md").read_text().find("NOT-VERIFIED") < 0


def test_inertia_loop_is_the_real_loop_on_the_heavier_plant(setup):
    """The inertia-error constraint's model against an independent twin: the real
    controller (designed for the nominal plant) closed around the plant with the masses
    +5 % (``closed_loop_matrix`` of the scaled plant), simulated tick by tick over the
    case's 1.0 s on link L's reference alone; link U's load angle is the coupling."""
    from servoforge.design.mfc.simulation import spot_weld_command

    ps, d, _ = setup
    pb = mfc_tune.make_problem(ps, mfc_tune.TuneOptions())
    f = np.array([12.0, 12.0, 2.1, 2.5, 6.8, 5.6])
    dd = mfc_tune.design_with(pb.d, f_ff=f[:2], f_fb=f[2:4], f_ob=f[4:])
    ctrl = mfc.discrete_controller(dd, TS, delay=1)
    plant = mfc_analysis.scaled_plant(ps, 0.0, pb.opts.inertia_error)
    A = mfc_analysis.closed_loop_matrix(plant, ctrl)
    _, Br, _ = mfc_tune.full_loop(ps, dd, TS)
    # the FF block does not see the plant: the heavier plant changes only the feedback rows
    idx = mfc_tune.tr_indices()
    tl = pb.inertia_loop()
    At = np.array(ca.Function("t", [tl.f], [tl.A])(f[2:]))
    assert_allclose(At, A[np.ix_(idx, idx)], rtol=0, atol=1e-12 * np.abs(A).max())
    rr = spot_weld_command(ps, duration=1.0 + 2 * TS, links="L").theta - np.array(d.pose)
    n = int(round(1.0 / TS))
    x, peak = np.zeros(A.shape[0]), 0.0
    for k in range(n):
        x = A @ x + Br @ rr[k]
        if (k + 1) % mfc_tune.TRK_DECIM == 0:
            peak = max(peak, abs(x[6]))  # link U's load angle (sampled as the model)
    cj = mfc_tune.inertia_metrics(pb, f)
    # two linear constructions of one loop: round-off over 8000 ticks
    assert_allclose(cj[1], peak, rtol=1e-8)
    # with no inertia error over the SIL's run it is the nominal constraint's figure (both
    # links: the columns are wired alike); the one-vertex cache is keyed by the error
    p0 = mfc_tune.make_problem(
        ps, mfc_tune.TuneOptions(inertia_error=0.0, inertia_duration=pb.opts.track_duration)
    )
    assert_allclose(
        mfc_tune.inertia_metrics(p0, f),
        mfc_tune.tracking_metrics(p0, f)["coupling_rad"],
        rtol=1e-12,
    )


def test_coupling_front_reports_an_unmet_bound():
    """A bound no design can meet (1 nrad) is reported not met, with the coupling violated
    and binding, never as confirmed (two IPOPT iterations: the reporting, not the optimum)."""
    ps = load_preset("thesis-2link")
    o = mfc_tune.TuneOptions(max_iter=2, grid_n=5)
    pb = mfc_tune.make_problem(ps, o)
    f = np.array(o.starts[0])

    class _Res:
        solves = [{"confirmed": True, "vertices": mfc_tune.link_vertices(o.lim)}]

    _Res.f = f
    (row,) = mfc_tune.coupling_front(pb, _Res, [(1e-9, 1e-9)])
    assert not row["confirmed"]
    assert "coupling_inertia" in row["violated"]
    assert "coupling_inertia" in row["binding"]
    assert row["coupling_inertia_rad"][1] > 1e-9


@pytest.mark.parametrize("bad", ["0", "-3", "1/2/3", "x", "nan"])
def test_cli_refuses_a_bad_inertia_bound(tmp_path, capsys, bad):
    """``--max-coupling-inertia-urad`` takes one or two positive numbers L/U: exit 2."""
    from servoforge.cli import main

    with pytest.raises(SystemExit) as e:
        main(["tune", "--out", str(tmp_path / "o"), "--max-coupling-inertia-urad", bad])
    assert e.value.code == 2
    assert "argument --max-coupling-inertia-urad" in capsys.readouterr().err
