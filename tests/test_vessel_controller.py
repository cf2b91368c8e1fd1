"""Marine surface vessel (thesis 2.2, 5.1): the model (2.12)-(2.17) against an independent
solve_ivp integration, the actuation of Fig. 5.3, and the adaptive backstepping maneuvering
controller (5.3)-(5.8) in closed loop with the thesis vessel (5.9)-(5.10) and current (5.1.5).

Closed loops: controller period 0.1 s, RK4 step 0.1 s, saturate_tau applied, linear thesis model,
w = (-1e4, -3e4, 0) N, vessels start at rest heading North unless stated.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nsb_gym.controllers.errors import InvalidGain, InvalidInput
from nsb_gym.controllers.vessel import (
    TAU_MAX,
    THESIS_CURRENT,
    THESIS_M,
    THESIS_N,
    THESIS_VESSEL,
    BacksteppingController,
    VesselModel,
    rk4_step,
    saturate_tau,
    sideslip,
    steady_turn_rate,
    sway_limit,
    wrap_angle,
)

DT = 0.1
W = np.array(THESIS_CURRENT)
AGAINST_CURRENT = np.arctan2(3.0, 1.0)  # heading into the thesis current, 71.57 deg
NONLINEAR = VesselModel(nonlinear=True)


# ----------------------------------------------------------------------------------- helpers
def simulate(ctrl, eta, nu, T, reference=None, model=THESIS_VESSEL, w=W, dt=DT):
    """Closed loop; ``reference`` (*shape, 2) NED velocity given every period (None: none).
    Returns a dict of (steps, *shape, ...) arrays: t, eta, nu (at the step start), tau (the
    controller's), applied (saturated), w_hat (after the step), under."""
    eta, nu = np.array(eta, dtype=float), np.array(nu, dtype=float)
    log = {k: [] for k in ("t", "eta", "nu", "tau", "applied", "w_hat", "under")}
    for k in range(int(round(T / dt))):
        if reference is not None:
            ctrl.set_reference(reference)
        tau = ctrl.control(eta, nu, dt)
        applied = saturate_tau(tau, nu[..., 0])
        for key, val in (("t", k * dt), ("eta", eta), ("nu", nu), ("tau", tau),
                         ("applied", applied), ("w_hat", ctrl.w_hat),
                         ("under", ctrl.underactuated)):
            log[key].append(np.copy(val))
        eta, nu = rk4_step(model, eta, nu, applied, w, dt)
    return {k: np.array(v) for k, v in log.items()}


def ned_velocity(log):
    psi, nu = log["eta"][..., 2], log["nu"]
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * nu[..., 0] - s * nu[..., 1], s * nu[..., 0] + c * nu[..., 1]], axis=-1)


def settle_time(t, bad):
    """First time after which ``bad`` (steps,) is False for good (inf if it is bad at the end)."""
    bad = np.asarray(bad)
    if bad[-1]:
        return np.inf
    idx = np.nonzero(bad)[0]
    return 0.0 if idx.size == 0 else float(t[idx[-1] + 1])


def current_error(w_hat):
    """|w_hat - w| over |w| (planar part; w_3 = 0 is compared through its own tolerance)."""
    return np.linalg.norm(w_hat[..., :2] - W[:2], axis=-1) / np.linalg.norm(W[:2])


def tracking_times(log, idx, speed, course):
    vel = ned_velocity(log)[(slice(None),) + idx]
    U, chi = np.hypot(vel[:, 0], vel[:, 1]), np.arctan2(vel[:, 1], vel[:, 0])
    t = log["t"]
    return (settle_time(t, np.abs(U - speed) > 0.02 * speed),
            settle_time(t, np.abs(wrap_angle(chi - course)) > np.deg2rad(2.0)),
            settle_time(t, current_error(log["w_hat"][(slice(None),) + idx]) > 0.02))


def hold_times(log, idx):
    t = log["t"]
    psi = log["eta"][(slice(None),) + idx + (2,)]
    return (settle_time(t, np.abs(wrap_angle(psi - AGAINST_CURRENT)) > np.deg2rad(1.0)),
            settle_time(t, current_error(log["w_hat"][(slice(None),) + idx]) > 0.02))


NE_1_5 = 1.5 * np.array([1.0, 1.0]) / np.sqrt(2.0)


# ------------------------------------------------------------------------ model and integrator
def reference_rhs(nonlinear, tau, w):
    """(2.12)+(2.14) written out with full matrices from the thesis formulas (independent of the
    module): deta = R(psi) nu, M dnu = tau + R^T w - N nu - C(nu) nu with C of (2.16)."""
    M, N = THESIS_M, THESIS_N

    def f(t, x):
        psi, nu = x[2], x[3:]
        c, s = np.cos(psi), np.sin(psi)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        force = tau + R.T @ w - N @ nu
        if nonlinear:
            u, v, r = nu
            a = M[1, 1] * v + M[1, 2] * r
            C = np.array([[0.0, 0.0, -a], [0.0, 0.0, M[0, 0] * u], [a, -M[0, 0] * u, 0.0]])
            force = force - C @ nu
        return np.concatenate([R @ nu, np.linalg.solve(M, force)])

    return f


@pytest.mark.parametrize("nonlinear", [False, True], ids=["linear", "nonlinear"])
def test_rk4_matches_solve_ivp(nonlinear):
    """RK4 at 0.1 s against solve_ivp (DOP853, rtol 1e-10, atol 1e-12) over 100 s of a
    piecewise-constant tau (surge, sway and yaw, new values every 1 s, integrated segment by
    segment), thesis current, from 1 m/s surge. Measured (234 m travelled): maximal position
    error / distance travelled 7e-12 (linear) and 1.5e-10 (nonlinear), velocity errors at most
    3e-9 of each component's range (u, v, r), heading error 7e-11 rad; asserted: 1 % (the brief)
    and 1e-6."""
    model = VesselModel(nonlinear=nonlinear)
    rng = np.random.default_rng(7)
    taus = np.column_stack([rng.uniform(-2e5, 7e5, 100), rng.uniform(-3.5e4, 3.5e4, 100),
                            rng.uniform(-3.5e6, 3.5e6, 100)])
    x = np.zeros(6)
    x[3] = 1.0
    eta, nu = x[:3].copy(), x[3:].copy()
    ref, ours = [np.concatenate([eta, nu])], [np.concatenate([eta, nu])]
    for tau in taus:
        sol = solve_ivp(reference_rhs(nonlinear, tau, W), (0.0, 1.0), x, method="DOP853",
                        rtol=1e-10, atol=1e-12, t_eval=np.linspace(0.1, 1.0, 10))
        assert sol.success
        x = sol.y[:, -1]
        ref.extend(sol.y.T)
        for _ in range(10):
            eta, nu = rk4_step(model, eta, nu, tau, W, DT)
            ours.append(np.concatenate([eta, nu]))
    ref, ours = np.array(ref), np.array(ours)
    distance = np.sum(np.hypot(*np.diff(ref[:, :2], axis=0).T))
    assert distance > 100.0  # the vessel did go somewhere
    pos_err = np.max(np.hypot(*(ours[:, :2] - ref[:, :2]).T)) / distance
    vel_err = np.max(np.abs(ours[:, 3:] - ref[:, 3:]), axis=0) / np.ptp(ref[:, 3:], axis=0)
    assert np.ptp(ref[:, 4]) > 0.05 and np.ptp(ref[:, 5]) > 1e-3  # sway and yaw were excited
    assert pos_err < 1e-2 and np.all(vel_err < 1e-2)
    assert pos_err < 1e-6 and np.all(vel_err < 1e-6)
    assert np.max(np.abs(ours[:, 2] - ref[:, 2])) < 1e-6


def test_nonlinear_and_linear_models_differ_by_coriolis():
    """The nonlinear model adds exactly -M^-1 C(nu) nu (so the cross-check above tests C)."""
    rng = np.random.default_rng(1)
    eta, nu = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)) * [3.0, 0.5, 0.05]
    tau = rng.normal(size=(4, 3)) * [1e5, 1e4, 1e6]
    _, d_lin = THESIS_VESSEL.derivative(eta, nu, tau, W)
    _, d_nl = NONLINEAR.derivative(eta, nu, tau, W)
    Cnu = np.einsum("...ij,...j->...i", NONLINEAR.coriolis(nu), nu)
    np.testing.assert_allclose(d_nl, d_lin - np.linalg.solve(THESIS_M, Cnu.T).T, rtol=1e-10,
                               atol=1e-14)
    assert np.abs(d_nl - d_lin).max() > 1e-3


def test_coriolis_is_the_skew_matrix_of_2_16():
    rng = np.random.default_rng(2)
    nu = rng.normal(size=(5, 4, 3)) * [3.0, 0.5, 0.05]
    C = NONLINEAR.coriolis(nu)
    assert C.shape == (5, 4, 3, 3)
    np.testing.assert_array_equal(C, -np.swapaxes(C, -1, -2))
    power = np.einsum("...i,...ij,...j->...", nu, C, nu)
    scale = np.einsum("...i,...i->...", nu, nu) * THESIS_M[1, 1]
    assert np.all(np.abs(power) <= 1e-12 * scale)
    u, v, r = nu[1, 2]
    M = THESIS_M
    np.testing.assert_allclose(C[1, 2], [[0, 0, -(M[1, 1] * v + M[1, 2] * r)],
                                         [0, 0, M[0, 0] * u],
                                         [M[1, 1] * v + M[1, 2] * r, -M[0, 0] * u, 0]])


def test_energy_balance_by_finite_differences():
    """Along the nonlinear model, d(1/2 nu^T M nu)/dt (central difference of RK4 steps of 1 ms)
    equals the power nu^T (tau + R^T w - D nu) with D = N: C does no work. And d(eta)/dt
    (central difference) equals R(psi) nu."""
    rng = np.random.default_rng(3)
    eta0 = np.column_stack([rng.normal(size=(6, 2)) * 100, rng.uniform(-np.pi, np.pi, 6)])
    nu0 = rng.normal(size=(6, 3)) * [3.0, 0.5, 0.05]
    tau = rng.normal(size=(6, 3)) * [3e5, 3e4, 3e6]
    h = 1e-3
    eta1, nu1 = rk4_step(NONLINEAR, eta0, nu0, tau, W, h)
    eta2, nu2 = rk4_step(NONLINEAR, eta1, nu1, tau, W, h)

    def energy(nu):
        return 0.5 * np.einsum("...i,ij,...j->...", nu, THESIS_M, nu)

    dE = (energy(nu2) - energy(nu0)) / (2 * h)
    psi = eta1[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    rw = np.column_stack([c * W[0] + s * W[1], -s * W[0] + c * W[1], np.full(6, W[2])])
    power = np.einsum("...i,...i->...", nu1, tau + rw - nu1 @ THESIS_N.T)
    scale = np.abs(nu1 * tau).sum(axis=1) + np.abs(nu1 * (nu1 @ THESIS_N.T)).sum(axis=1)
    assert np.all(np.abs(dE - power) < 1e-6 * scale)
    deta_fd = (eta2 - eta0) / (2 * h)
    deta, _ = NONLINEAR.derivative(eta1, nu1, tau, W)
    np.testing.assert_allclose(deta_fd, deta, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(deta[:, 0], c * nu1[:, 0] - s * nu1[:, 1])
    np.testing.assert_allclose(deta[:, 1], s * nu1[:, 0] + c * nu1[:, 1])


def test_derivative_broadcasts_tau_and_current():
    eta, nu = np.zeros((2, 3, 3)), np.ones((2, 3, 3))
    d_eta, d_nu = THESIS_VESSEL.derivative(eta, nu, np.zeros(3), W)
    d_eta2, d_nu2 = THESIS_VESSEL.derivative(eta, nu, np.zeros((2, 3, 3)),
                                             np.broadcast_to(W, (2, 3, 3)))
    np.testing.assert_array_equal(d_nu, d_nu2)
    assert d_eta.shape == d_nu.shape == (2, 3, 3)


# ----------------------------------------------------------------------------------- actuation
def test_sway_limit_follows_fig_5_3():
    u = np.array([0.0, 0.5, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 10.0, -1.5, -3.0])
    expected = np.array([3.5e4, 3.5e4, 3.5e4, 2.625e4, 1.75e4, 8.75e3, 0, 0, 0, 1.75e4, 0])
    np.testing.assert_allclose(sway_limit(u), expected, rtol=0, atol=1e-9)
    big = np.broadcast_to([1e7, -1e7, 1e8], (u.size, 3))
    sat = saturate_tau(big, u)
    np.testing.assert_array_equal(sat[:, 0], TAU_MAX[0])
    np.testing.assert_array_equal(sat[:, 2], TAU_MAX[2])
    np.testing.assert_allclose(sat[:, 1], -expected, atol=1e-9)
    assert np.all(sat[u >= 2.0, 1] == 0.0)
    inside = np.array([3e5, 1e4, -2e6])
    np.testing.assert_array_equal(saturate_tau(inside, 0.5), inside)
    np.testing.assert_allclose(saturate_tau(inside, 1.8)[1], 0.2 * 3.5e4, rtol=1e-12)


def test_steady_turn_rate_of_the_thesis_vessel():
    r = steady_turn_rate(THESIS_VESSEL)
    N = THESIS_N
    v = -N[1, 2] * r / N[1, 1]
    assert np.isclose(N[2, 1] * v + N[2, 2] * r, TAU_MAX[2])
    assert 0.0075 < r < 0.0077


@pytest.mark.parametrize("actuation", ["auto", "full"])
def test_cruise_above_2_m_s_has_zero_sway_force(actuation):
    """At 3 m/s (start at 3 m/s heading North, reference 3 m/s toward North-East) the applied
    sway force is exactly 0 at every step: "auto" switches to the underactuated law (tau2 = 0 is
    commanded), "full" commands sway force that saturate_tau removes. Measured: course within
    2 deg after 171 s ("auto", with the low-passed measured sideslip) / 139 s ("full", which
    keeps a 0.4 deg course offset: its sway is not controlled at that speed), speed within 2 %
    throughout, current estimate within 2 % after 31 s; course error at 250 s 0.08 deg ("auto";
    0.38 deg without the sideslip compensation), 0.40 deg ("full")."""
    ctrl = BacksteppingController(actuation=actuation)
    ref = 3.0 * np.array([1.0, 1.0]) / np.sqrt(2.0)
    log = simulate(ctrl, np.zeros(3), [3.0, 0.0, 0.0], 250.0, reference=ref)
    assert np.all(log["nu"][:, 0] > 2.0)
    assert np.all(log["applied"][:, 1] == 0.0)
    if actuation == "auto":
        assert np.all(log["under"]) and np.all(log["tau"][:, 1] == 0.0)
    else:
        assert not np.any(log["under"]) and np.abs(log["tau"][:, 1]).max() > 1e5
    t_speed, t_course, t_w = tracking_times(log, (), 3.0, np.pi / 4)
    assert t_speed < 1.0 and t_course < 200.0 and t_w < 60.0
    vel = ned_velocity(log)[-1]
    course_error = abs(np.rad2deg(np.arctan2(vel[1], vel[0])) - 45.0)
    assert course_error < (0.25 if actuation == "auto" else 0.6)


# --------------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def full_run():
    """Two vessels, "full": vessel 0 commanded 1.5 m/s toward North-East, vessel 1 on hold."""
    ctrl = BacksteppingController(THESIS_VESSEL, (2,), actuation="full")
    ctrl.hold(np.array([False, True]))
    ref = np.array([NE_1_5, [0.0, 0.0]])
    return simulate(ctrl, np.zeros((2, 3)), np.zeros((2, 3)), 320.0, reference=ref)


def test_full_actuation_tracks_velocity(full_run):
    """Measured: speed within 2 % after 28 s, course within 2 deg after 141 s (the yaw torque
    limit: the heading reference is rate-limited to 0.8 x 0.44 deg/s), current estimate within
    2 % after 31 s; final errors below 1e-6."""
    t_speed, t_course, t_w = tracking_times(full_run, (0,), 1.5, np.pi / 4)
    assert t_speed < 40.0 and t_course < 170.0 and t_w < 60.0
    vel = ned_velocity(full_run)[-1, 0]
    assert abs(np.hypot(*vel) - 1.5) < 1e-4 and abs(np.arctan2(vel[1], vel[0]) - np.pi / 4) < 1e-4
    np.testing.assert_allclose(full_run["w_hat"][-1, 0], W, atol=50.0)
    assert np.abs(full_run["applied"][:, 0, 1]).max() > 0  # the sway thruster was used


def test_full_actuation_hold_faces_the_current(full_run):
    """Hold (5.1.5): heading within 1 deg of atan2(3e4, 1e4) = 71.6 deg after 210 s (a 72 deg
    turn at the rate limit), current estimate within 2 % after 31 s, the vessel then at rest
    (it drifted 25 m during the turn) with only surge thrust |w| = 3.16e4 N."""
    t_head, t_w = hold_times(full_run, (1,))
    assert t_head < 250.0 and t_w < 60.0
    assert np.hypot(*full_run["nu"][-1, 1, :2]) < 1e-3
    assert np.hypot(*full_run["eta"][-1, 1, :2]) < 40.0
    final = full_run["applied"][-1, 1]
    assert abs(final[0] - np.linalg.norm(W)) < 100.0
    assert abs(final[1]) < 1e3 and abs(final[2]) < 1e4


def test_underactuated_hold_and_tracking():
    """"under": tau2 = 0 always. Vessel 0 at 1.5 m/s toward North-East (psi_NSB = chi_NSB - beta
    with the low-passed measured sideslip): course within 2 deg after 199 s; vessel 1 on hold:
    heading within 1 deg after 209 s, current estimate within 2 % after 31 s. Course error at
    320 s: 0.17 deg (0.76 deg without the sideslip compensation)."""
    ctrl = BacksteppingController(THESIS_VESSEL, (2,), actuation="under")
    ctrl.hold(np.array([False, True]))
    log = simulate(ctrl, np.zeros((2, 3)), np.zeros((2, 3)), 320.0,
                   reference=np.array([NE_1_5, [0.0, 0.0]]))
    assert np.all(log["tau"][..., 1] == 0.0) and np.all(log["under"])
    t_speed, t_course, t_w = tracking_times(log, (0,), 1.5, np.pi / 4)
    assert t_speed < 60.0 and t_course < 240.0 and t_w < 60.0
    vel = ned_velocity(log)[-1, 0]  # sideslip compensated: 0.17 deg (0.76 deg with beta = 0)
    assert abs(np.rad2deg(np.arctan2(vel[1], vel[0])) - 45.0) < 0.4
    t_head, t_w = hold_times(log, (1,))
    assert t_head < 250.0 and t_w < 60.0


def test_nonlinear_model_closed_loop():
    """Nonlinear model (C(nu) + D in the controller and the plant): measured course within
    2 deg after 144 s (estimate within 2 % after 152 s), hold heading within 1 deg after 210 s
    (estimate within 2 % after 31 s)."""
    ctrl = BacksteppingController(NONLINEAR, (2,), actuation="full")
    ctrl.hold(np.array([False, True]))
    log = simulate(ctrl, np.zeros((2, 3)), np.zeros((2, 3)), 320.0, model=NONLINEAR,
                   reference=np.array([NE_1_5, [0.0, 0.0]]))
    t_speed, t_course, t_w = tracking_times(log, (0,), 1.5, np.pi / 4)
    assert t_speed < 40.0 and t_course < 170.0 and t_w < 200.0
    t_head, t_w = hold_times(log, (1,))
    assert t_head < 250.0 and t_w < 60.0


def test_without_heading_rate_limit():
    """max_turn_rate=None (the bare low-pass filter of the thesis): the yaw torque saturates for
    most of each turn and the anti-windup carries the estimate through. Measured: course within
    2 deg after 112 s (the turn at full torque, faster than at the default 80 % rate limit),
    estimate within 2 % after 179 s; hold heading within 1 deg after 239 s."""
    ctrl = BacksteppingController(THESIS_VESSEL, (2,), actuation="full", max_turn_rate=None)
    ctrl.hold(np.array([False, True]))
    log = simulate(ctrl, np.zeros((2, 3)), np.zeros((2, 3)), 400.0,
                   reference=np.array([NE_1_5, [0.0, 0.0]]))
    t_speed, t_course, t_w = tracking_times(log, (0,), 1.5, np.pi / 4)
    assert t_course < 150.0 and t_w < 250.0
    t_head, t_w = hold_times(log, (1,))
    assert t_head < 300.0 and t_w < 300.0
    assert np.sum(log["applied"][:, 1, 2] != log["tau"][:, 1, 2]) * DT > 80.0  # yaw saturated


def test_adaptive_law_winds_up_without_anti_windup():
    """The same North-East run without the auxiliary anti-windup system: while the turn
    saturates the yaw torque the estimate of (5.7) winds up to more than 10 times |w| (measured:
    130 times, still 128 times at 250 s); with it (the default) it is within 2 % after 31 s."""
    ctrl = BacksteppingController(actuation="full", anti_windup="none")
    log = simulate(ctrl, np.zeros(3), np.zeros(3), 250.0, reference=NE_1_5)
    err = current_error(log["w_hat"])
    assert err.max() > 10.0 and err[-1] > 0.5


def test_auto_switch_keeps_alpha2_continuous():
    """"auto" with a constant beta = 0.05 rad (so alpha2 = U sin beta is not 0): accelerating to
    3 m/s crosses u = 2 m/s upward, slowing to 1 m/s crosses it back. At the first switch the
    alpha2 ODE starts at the filtered alpha2, at the second the filter starts at the ODE state, so
    tau does not jump (measured: |dtau3| 1.3e5 N m up, where the derivative of alpha2 changes,
    and 1.6e3 N m down, |dtau2| 2 N down; a restart of alpha2 at 0 would change tau3 by about
    N32 alpha2 = 1e6 N m, one at the filter's own alpha2 = U sin beta tau2 by 1e5 N)."""
    ctrl = BacksteppingController(actuation="auto")
    eta, nu = np.zeros(3), np.zeros(3)
    taus, under = [], []
    for k in range(600):
        speed = 3.0 if k < 500 else 1.0
        ctrl.set_reference(speed * np.array([1.0, 1.0]) / np.sqrt(2.0), beta=0.05)
        tau = ctrl.control(eta, nu, DT)
        applied = saturate_tau(tau, nu[0])
        taus.append(tau)
        under.append(bool(ctrl.underactuated))
        eta, nu = rk4_step(THESIS_VESSEL, eta, nu, applied, W, DT)
    taus, under = np.array(taus), np.array(under)
    up, down = np.nonzero(np.diff(under.astype(int)))[0] + 1
    assert under[up] and not under[down] and 100 < up < 500 < down
    jump_up = np.abs(taus[up] - taus[up - 1])
    jump_down = np.abs(taus[down] - taus[down - 1])
    trend = np.abs(np.diff(taus[up - 5:up], axis=0)).max(axis=0)
    assert jump_up[0] < 3 * trend[0] and jump_up[2] < 3e5
    assert jump_down[1] < 1e3 and jump_down[2] < 1e4


def test_batch_equals_single_vessels():
    """A (2, 3) batch (mixed initial states, references, holds; "auto" so some switch) equals the
    six single-vessel controllers to the last bit (asserted to 1e-12 relative)."""
    rng = np.random.default_rng(4)
    S = (2, 3)
    eta0 = np.concatenate([rng.uniform(-50, 50, S + (2,)), rng.uniform(-3, 3, S + (1,))], -1)
    nu0 = np.zeros(S + (3,))
    nu0[..., 0] = rng.uniform(0.0, 3.0, S)
    ref = rng.uniform(-2.5, 2.5, S + (2,))
    held = np.zeros(S, dtype=bool)
    held[0, 1] = held[1, 2] = True
    batch = BacksteppingController(THESIS_VESSEL, S, actuation="auto")
    batch.hold(held)
    logb = simulate(batch, eta0, nu0, 60.0, reference=ref)
    assert logb["under"].any() and not logb["under"].all()
    for i in range(2):
        for j in range(3):
            single = BacksteppingController(THESIS_VESSEL, (), actuation="auto")
            if held[i, j]:
                single.hold()
            logs = simulate(single, eta0[i, j], nu0[i, j], 60.0, reference=ref[i, j])
            for key in ("eta", "nu", "tau", "w_hat"):
                a, b = logb[key][:, i, j], logs[key]
                assert np.all(np.abs(a - b) <= 1e-12 * (np.abs(b) + 1.0)), key


def test_reset_mask_starts_a_fresh_episode():
    ctrl = BacksteppingController(THESIS_VESSEL, (2,), w_hat0=(-5e3, 0.0, 0.0))
    ref = np.array([NE_1_5, [1.0, -0.5]])
    log = simulate(ctrl, np.zeros((2, 3)), np.zeros((2, 3)), 20.0, reference=ref)
    before = ctrl.w_hat
    ctrl.reset(np.array([True, False]))
    np.testing.assert_array_equal(ctrl.w_hat[0], [-5e3, 0.0, 0.0])
    np.testing.assert_array_equal(ctrl.w_hat[1], before[1])
    eta = np.array([[10.0, 5.0, 0.3], [0.0, 0.0, 0.0]])
    nu = np.array([[0.5, 0.0, 0.0], log["nu"][-1, 1]])
    after = simulate(ctrl, eta, nu, 10.0, reference=ref)
    fresh = simulate(BacksteppingController(w_hat0=(-5e3, 0.0, 0.0)), eta[0], nu[0], 10.0,
                     reference=ref[0])
    np.testing.assert_array_equal(after["tau"][:, 0], fresh["tau"])


def test_hold_then_release():
    ctrl = BacksteppingController()
    ctrl.set_reference(NE_1_5)
    log = simulate(ctrl, np.zeros(3), [1.5, 0.0, 0.0], 60.0)
    ctrl.hold()
    assert ctrl.held
    eta, nu = rk4_step(THESIS_VESSEL, log["eta"][-1], log["nu"][-1], log["applied"][-1], W, DT)
    log = simulate(ctrl, eta, nu, 80.0)
    assert abs(log["nu"][-1, 0]) < 0.02 and np.hypot(*log["nu"][-1, :2]) < 0.2
    ctrl.release()
    eta, nu = rk4_step(THESIS_VESSEL, log["eta"][-1], log["nu"][-1], log["applied"][-1], W, DT)
    log = simulate(ctrl, eta, nu, 60.0)
    assert abs(np.hypot(*log["nu"][-1, :2]) - 1.5) < 0.05


def test_heading_reference_takes_the_short_way_across_pi():
    """Heading 178.9 deg, course reference -179 deg (= 181 deg): the vessel turns 2 deg, through
    180 deg, not 358 deg the other way (psi is not wrapped by the integrator)."""
    ctrl = BacksteppingController()
    ref = np.array([np.cos(np.deg2rad(-179.0)), np.sin(np.deg2rad(-179.0))])
    psi0 = np.pi - 0.02
    log = simulate(ctrl, [0.0, 0.0, psi0], [1.0, 0.0, 0.0], 60.0, reference=ref, w=np.zeros(3))
    psi = log["eta"][:, 2]
    assert psi.min() > psi0 - 0.01 and psi.max() < np.pi + 0.05
    assert abs(psi[-1] - np.deg2rad(181.0)) < np.deg2rad(0.5)


def test_slow_reference_keeps_heading():
    """Below 0.05 m/s the heading reference is kept (no turn toward a 0.01 m/s reference to the
    South); at 0.1 m/s the vessel turns."""
    for speed, turns in ((0.01, False), (0.1, True)):
        ctrl = BacksteppingController()
        log = simulate(ctrl, [0.0, 0.0, 0.5], np.zeros(3), 30.0,
                       reference=np.array([-speed, 0.0]), w=np.zeros(3))
        turned = abs(log["eta"][-1, 2] - 0.5)
        assert (turned > np.deg2rad(5.0)) == turns


def test_sideslip_and_wrap():
    nu = np.array([[1.0, 0.1, 0.0], [0.01, 0.02, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(sideslip(nu), [np.arctan2(0.1, 1.0), 0.0, np.pi])
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1]),
                               [-np.pi, -np.pi, -np.pi / 2, 0.1])


# --------------------------------------------------------------------------------- bad input
def test_bad_input_raises_invalid_input():
    ok3 = np.zeros(3)
    with pytest.raises(InvalidInput, match="M"):
        VesselModel(M=np.eye(2))
    with pytest.raises(InvalidInput, match="M"):
        VesselModel(M=-np.eye(3))
    with pytest.raises(InvalidInput, match="N"):
        VesselModel(N=np.full((3, 3), np.nan))
    with pytest.raises(InvalidInput, match="eta"):
        THESIS_VESSEL.derivative(np.zeros((2, 3)), ok3, ok3)
    with pytest.raises(InvalidInput, match="nu"):
        THESIS_VESSEL.derivative(ok3, [0.0, np.nan, 0.0], ok3)
    with pytest.raises(InvalidInput, match="nu"):
        THESIS_VESSEL.coriolis(np.zeros(2))
    with pytest.raises(InvalidInput, match="tau"):
        rk4_step(THESIS_VESSEL, ok3, ok3, np.zeros(2), W, DT)
    with pytest.raises(InvalidInput, match="w"):
        rk4_step(THESIS_VESSEL, ok3, ok3, ok3, np.zeros(2), DT)
    for dt in (0.0, -0.1, np.nan, "x"):
        with pytest.raises(InvalidInput, match="dt"):
            rk4_step(THESIS_VESSEL, ok3, ok3, ok3, W, dt)
    with pytest.raises(InvalidInput, match="tau"):
        saturate_tau(np.zeros(2), 0.0)
    with pytest.raises(InvalidInput, match="u"):
        saturate_tau(ok3, np.nan)
    with pytest.raises(InvalidInput, match="u"):
        saturate_tau(np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(InvalidInput, match="actuation"):
        BacksteppingController(actuation="half")
    with pytest.raises(InvalidInput, match="anti_windup"):
        BacksteppingController(anti_windup="maybe")
    with pytest.raises(InvalidInput, match="w_hat0"):
        BacksteppingController(shape=(2,), w_hat0=np.zeros((3, 3)))
    with pytest.raises(InvalidInput, match="filter_time_constant"):
        BacksteppingController(filter_time_constant=0.0)
    with pytest.raises(InvalidInput, match="model"):
        BacksteppingController(model="vessel")
    with pytest.raises(InvalidGain, match="K2"):
        BacksteppingController(K2=(1.0, -1.0, 1.0))
    with pytest.raises(InvalidGain, match="Gamma"):
        BacksteppingController(Gamma=(1.0, 1.0))
    with pytest.raises(InvalidGain, match="k1"):
        BacksteppingController(k1=0.0)
    ctrl = BacksteppingController(THESIS_VESSEL, (2, 3))
    good = np.zeros((2, 3, 3))
    with pytest.raises(InvalidInput, match="eta"):
        ctrl.control(np.zeros((3, 3)), good, DT)
    bad = good.copy()
    bad[1, 2, 0] = np.inf
    with pytest.raises(InvalidInput, match="nu"):
        ctrl.control(good, bad, DT)
    with pytest.raises(InvalidInput, match="dt"):
        ctrl.control(good, good, -1.0)
    with pytest.raises(InvalidInput, match="velocity_ned"):
        ctrl.set_reference(np.zeros((2, 3, 3)))
    with pytest.raises(InvalidInput, match="velocity_ned"):
        ctrl.set_reference(np.full((2, 3, 2), np.nan))
    with pytest.raises(InvalidInput, match="beta"):
        ctrl.set_reference(np.zeros((2, 3, 2)), beta=np.zeros(3))
    with pytest.raises(InvalidInput, match="mask"):
        ctrl.hold(np.ones((2, 3), dtype=int))
    with pytest.raises(InvalidInput, match="mask"):
        ctrl.reset(np.ones(3, dtype=bool))
    with pytest.raises(InvalidInput, match="mask"):
        ctrl.release(np.ones((3, 2), dtype=bool))
    assert isinstance(InvalidInput("x"), ValueError)
