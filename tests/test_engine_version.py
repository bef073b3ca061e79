"""The engine version moves with the numbers: a fingerprint of reference outputs is pinned to it.

If this test fails, the code now computes different numbers than the engine version it
declares. If the change is intended, bump ``soaprl.engine.ENGINE_VERSION`` and add the new
fingerprint to :data:`FINGERPRINTS` (results files of the old engine are then refused
instead of being mixed with new numbers); if not, the change is a regression.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from soaprl.engine import ENGINE_VERSION
from soaprl.objectives.reward import LinearReward
from soaprl.rl.training import TrainConfig, make_rollout, run_training
from soaprl.task import get_task
from tests.rl.helpers import lqr_theta

#: Engine version -> fingerprint of :func:`reference_outputs`.
FINGERPRINTS = {
    # 2 and 3 are the hashes of these outputs without the entries their successors added
    # (3: cartpole-reuse-*, the reuse protocol; 4: cartpole-learned-capped-*, ties at the cap).
    2: "9be22c5231cc50edd43eedca44689402d83446d4bda3d50614bd2d8db545d207",
    3: "9e47ef8b4474334e156adc78c53e68028abf89cf2a5c0dca346cc686a1f68dbb",
    4: "3648b9590c0d8fbb21fcd72a428d3da72d95596c748b2a4b55a2c5947b4d4597",
}


def _round(values: object) -> list[float]:
    # Eight significant digits: far above the kernels' round-off, far below any real change.
    arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    return [float(f"{v:.8g}") for v in arr]


def reference_outputs() -> dict[str, list[float]]:
    """Rollouts and short policy searches of both built-in tasks, under both reward kinds."""
    cart = get_task("cartpole")
    spec = cart.reward_features()
    rng = np.random.default_rng(0)
    reward = LinearReward(spec, rng.normal(size=spec.n_features), task="cartpole", method="test")
    out: dict[str, list[float]] = {}
    for name, body in (("baseline", None), ("learned", reward.to_dict())):
        config = TrainConfig(reward=body, reward_name=name, episodes=60, eval_every=20, max_steps=300,
                             seed=3)
        run = run_training(config, 1)
        out[f"cartpole-{name}-steps"] = _round(run.steps)
        out[f"cartpole-{name}-returns"] = _round(run.returns)
        out[f"cartpole-{name}-theta"] = _round(run.final_theta[:16])
        out[f"cartpole-{name}-lqr"] = _round(make_rollout(config).run(lqr_theta()).ret)
    # A reuse run (the reuse protocol: the start rolled out first, exploration scaled), on the
    # heavy-pole scenario where a start near LQR does not balance at once.
    reuse = TrainConfig(scenario="heavy-pole-teach-start", init_theta=tuple(float(v) for v in lqr_theta()),
                        episodes=40, eval_every=10, max_steps=300, seed=3)
    run = run_training(reuse, 0)
    out["cartpole-reuse-steps"] = _round(run.steps)
    out["cartpole-reuse-eval-steps"] = _round(run.eval_steps)
    out["cartpole-reuse-theta"] = _round(run.final_theta[:16])
    # A learned reward from a policy that mostly reaches the cap (300 steps): PoWER's memory
    # fills with capped rollouts, where the tie rule decides (engine 4).
    capped = TrainConfig(reward=reward.to_dict(), reward_name="learned", episodes=80, eval_every=20,
                         max_steps=300, seed=3, init_theta=tuple(lqr_theta()), search={"sigma": 1.0})
    run = run_training(capped, 0)
    out["cartpole-learned-capped-steps"] = _round(run.steps)
    out["cartpole-learned-capped-theta"] = _round(run.final_theta[:16])
    vs = TrainConfig(task="visual-servo", scenario="locked-arm", episodes=12, eval_every=6, seed=1)
    run = run_training(vs, 0)
    out["visual-servo-env-returns"] = _round(run.env_returns)
    out["visual-servo-theta"] = _round(run.final_theta)
    return out


def fingerprint() -> str:
    """SHA-256 of the canonical JSON of :func:`reference_outputs`."""
    text = json.dumps(reference_outputs(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def test_the_numbers_match_the_declared_engine_version():
    got = fingerprint()
    assert ENGINE_VERSION in FINGERPRINTS, (
        f"engine version {ENGINE_VERSION} has no recorded fingerprint; add {ENGINE_VERSION}: {got!r}"
    )
    assert FINGERPRINTS[ENGINE_VERSION] == got, (
        f"the numbers changed (fingerprint {got}) but soaprl.engine.ENGINE_VERSION is still "
        f"{ENGINE_VERSION}: bump it and record the new fingerprint in tests/test_engine_version.py"
    )
