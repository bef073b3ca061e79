"""COACH's step rules: the normalized step moves the action by alpha e on any grid; the plain
one (the paper's, the built-in tasks') is unchanged; settings come from the task, the CLI and
the API; a stalled teaching run says so."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.api import coach_config
from soaprl.coach import STALL_WINDOW, TASK_FILE_COACH, Coach, CoachConfig
from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.policy import LinearPolicy
from soaprl.task import get_task


def _grid(d: int) -> RBFSpec:
    return RBFSpec.grid(range(d), [-1.0] * d, [1.0] * d, [3] * d, d)


@pytest.mark.parametrize("d", [2, 4, 6])
def test_the_normalized_step_moves_the_action_by_alpha_e_whatever_the_grid(d):
    spec = _grid(d)
    pol = LinearPolicy(spec)
    coach = Coach(pol, CoachConfig(step_rule="normalized", error_magnitude=0.3, credit_delays=(0,)))
    s = np.linspace(-0.4, 0.3, d)
    f = spec(s)
    coach.step(f, np.array([1], dtype=np.int8))
    h_model = 0.4  # H moved from 0 to beta * (1 - 0), whatever f . f
    assert coach.psi[0] @ f == pytest.approx(h_model)
    assert pol.predict(s)[0] == pytest.approx((h_model + 0.05) * 0.3)


def test_the_plain_step_is_the_papers_and_shrinks_with_the_grid():
    moves = []
    for d in (2, 6):
        spec = _grid(d)
        pol = LinearPolicy(spec)
        coach = Coach(pol, CoachConfig(credit_delays=(0,)))  # plain, e = 5
        f = spec(np.zeros(d))
        coach.step(f, np.array([1], dtype=np.int8))
        alpha = min(0.4 * (f @ f) + 0.05, 1.0)
        np.testing.assert_array_equal(pol.theta[0], alpha * 1.0 * 5.0 * f)
        moves.append(pol.predict(np.zeros(d))[0])
    assert moves[1] < moves[0] / 10


def test_corrections_that_do_not_move_the_action_are_reported_once():
    spec = _grid(6)
    rng = np.random.default_rng(0)
    for rule, stalls in (("plain", True), ("normalized", False)):
        e = 5.0 if rule == "plain" else 0.5
        coach = Coach(LinearPolicy(spec), CoachConfig(step_rule=rule, error_magnitude=e,
                                                      credit_delays=(0,)))
        for _ in range(STALL_WINDOW + 5):
            # A teacher pushing the same way at spread-out states (alpha stays near its floor).
            coach.step(spec(rng.uniform(-1, 1, 6)), np.array([1], dtype=np.int8))
        warning = coach.stall_warning()
        assert (warning is not None) == stalls
        if stalls:
            assert warning.startswith("warning:") and "\n" not in warning


def test_settings_come_from_the_task_then_the_caller():
    cart = get_task("cartpole")
    assert cart.coach == {} and coach_config(cart, None) == CoachConfig()  # the paper's, unchanged
    assert coach_config(cart, None, step_rule="normalized", error_magnitude=0.2).error_magnitude == 0.2
    with pytest.raises(SoaprlError, match="step_rule"):
        coach_config(cart, None, step_rule="huge")
    with pytest.raises(SoaprlError, match="error_magnitude"):
        CoachConfig(error_magnitude="big")  # type: ignore[arg-type]
    assert CoachConfig.from_dict({"error_magnitude": 5.0}).step_rule == "plain"  # old sessions
    assert TASK_FILE_COACH["step_rule"] == "normalized"


def test_a_task_file_defaults_to_the_normalized_step_and_records_it(tmp_path):
    from soaprl.api import teach
    from tests.test_taskfile import BASE, _write

    task = get_task(_write(tmp_path, BASE))
    assert task.coach == TASK_FILE_COACH
    plain = get_task(_write(tmp_path, BASE + "[coach]\nstep_rule = 'plain'\n", "plain.toml"))
    assert plain.coach["error_magnitude"] == CoachConfig.error_magnitude
    result = teach(str(tmp_path / "task.toml"), teacher="oracle", session=tmp_path / "s.db",
                   max_episodes=2, coach_beta=0.3)
    recorded = result.session.config
    assert recorded["coach_resolved"]["step_rule"] == "normalized"
    assert recorded["config"]["coach"]["beta"] == 0.3
    assert recorded["config"]["coach"]["error_magnitude"] == TASK_FILE_COACH["error_magnitude"]
