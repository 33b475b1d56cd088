"""The estimated disturbance at the controller's boundary: its check, the closed loop's
fallback when it is not finite, and the offset-free input target of the cost."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from auv_lmpc.controllers.base import DisturbanceError
from auv_lmpc.controllers.ocp import OCPWeights, TrackingOCP
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vehicle import disturbance_force, load_vehicle

FALCON = load_vehicle("falcon")
D = np.array([0.1, 0.25, 15.0, -20.0, 3.0])


@pytest.mark.parametrize("kind", ["lmpc", "backstepping"])
def test_set_disturbance_names_the_non_finite_component_and_keeps_the_last(kind: str) -> None:
    sc = load_scenario("case1-current-ekf")
    cfg = sc.controller.model_copy(update={"kind": kind, "offset_free": True})
    ctrl = cfg.build(FALCON, sc.build_reference())
    ctrl.reset(0.0, sc.initial_state.state, np.zeros(4))
    ctrl.set_disturbance(D)
    with pytest.raises(DisturbanceError, match=r"b_v = inf is not finite"):
        ctrl.set_disturbance(np.array([0.1, 0.25, 15.0, np.inf, 3.0]))
    with pytest.raises(DisturbanceError, match="expected the 5 components"):
        ctrl.set_disturbance(np.zeros(3))
    np.testing.assert_array_equal(ctrl._disturbance, D)
    assert issubclass(DisturbanceError, ValueError)


def test_offset_free_cost_does_not_charge_the_thrust_that_cancels_the_disturbance() -> None:
    kw = dict(
        horizon=2,
        sampling_period=0.2,
        weights=OCPWeights(np.ones(6), np.full(4, 1e-2), np.ones(6)),
        limits=load_scenario("case1").controller.limits(FALCON),
    )
    plain, aware = TrackingOCP(FALCON, **kw), TrackingOCP(FALCON, disturbance=True, **kw)
    assert plain.input_target is None
    x0 = np.array([0.2, -0.4, 1.2, 0.4, -0.05, 0.1])
    T_w = np.asarray(aware.input_target(x0, D)).reshape(-1)
    # T_w produces the force -w that cancels the disturbance's force at x0.
    w = np.asarray(disturbance_force(FALCON, x0, D[:2], D[2:])).reshape(-1)
    np.testing.assert_allclose(FALCON.B @ T_w, -w, atol=1e-9)
    X = np.tile(x0, (3, 1))
    ref = np.zeros((3, 6))

    def J(ocp: TrackingOCP, U: np.ndarray, theta: np.ndarray | None) -> float:
        p = ocp.parameters(x0, np.zeros(4), ref, np.zeros(4), 0.0, theta)
        return float(ca.Function("J", [ocp.w, ocp.p], [ocp.J])(ocp.pack(X, U), p))

    # Holding T_w on the aware model costs what holding nothing costs on the plain one.
    assert J(aware, np.tile(T_w, (2, 1)), D) == pytest.approx(J(plain, np.zeros((2, 4)), None))
    assert J(aware, np.zeros((2, 4)), D) > J(plain, np.zeros((2, 4)), None) + 1.0


def test_offset_free_qp_layouts_agree() -> None:
    # The input target enters the condensed and stage-wise QPs as a linear term and the
    # sparse one through the NLP's cost: the three must give the same minimiser.
    from auv_lmpc.controllers.qp import make_qp

    sc = load_scenario("case1-current-ekf")
    ctrl = sc.controller.build(FALCON, sc.build_reference())
    state = sc.initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    ctrl.set_disturbance(D)
    prob = ctrl.prepare(0.0, state)
    w_bar = ctrl.initial_guess(prob)
    U = {
        s: ctrl.ocp.unpack(make_qp(ctrl.ocp, s)(w_bar, prob.p))[1]
        for s in ("daqp", "hpipm", "qpoases-sparse")
    }
    for s in ("hpipm", "qpoases-sparse"):
        assert np.max(np.abs(U[s] - U["daqp"])) < 1e-3, s


def test_consistency_verdict_on_synthetic_nees() -> None:
    # The band is the 95 % interval of the 50-run average of chi^2(n) draws: exactly
    # consistent draws put about 95 % of the instants inside it (so ">= 95 %" holds about
    # half the time); a covariance twice too large (NEES halved) or too small fails.
    from scipy.stats import chi2

    from auv_lmpc.estimation.consistency import ConsistencyResult
    from auv_lmpc.estimation.metrics import NEES_BLOCKS, NEES_COMPONENTS, nees_band

    rng = np.random.default_rng(0)
    M, K = 50, 2000

    def result(scale: float) -> ConsistencyResult:
        def draw(dof: int) -> np.ndarray:
            return scale * chi2.rvs(dof, size=(M, K), random_state=rng)

        blocks = {name: draw(len(rows)) for name, rows in NEES_BLOCKS.items()}
        band = nees_band(M, NEES_COMPONENTS)
        t = np.arange(K) * 0.2
        return ConsistencyResult(
            "synthetic", tuple(range(M)), t, draw(NEES_COMPONENTS), band, 0.0, {}, [], blocks
        )

    exact = result(1.0)
    assert exact.fraction_inside == pytest.approx(0.95, abs=0.015)
    for fig in exact.block_figures().values():
        assert fig["inside"] == pytest.approx(0.95, abs=0.015)
    for scale in (0.5, 2.0):
        wrong = result(scale)
        assert wrong.fraction_inside < 0.05 and not wrong.consistent
