"""Transfer scenarios of the cart-pole study (paper section IV-A), by name.

``nominal`` is the situation of the second teaching run (the run whose policy and chained SOAP
reward the RL stage reuses): nominal dynamics, s0 = [0, 0, 0, -0.6]; ``nominal-run1`` is the
first teaching run's, s0 = [0, 0, 0, 0.01] (Fig. 2 is shown from both: "the same initial
conditions as the teaching"). The others change the initial state or the masses so that the
taught policy fails early there. The start states were chosen by measuring real taught
policies (the ``noisy`` teacher, the paper's two chained runs, teacher seeds 0-4; numbers in
docs/rl.md and benchmarks/taught_policy_scenarios.py). With this LQR-based simulated teacher
a doubled pole mass alone does not break the taught policy (it still balances 5000 steps from
the teaching start for most seeds), so ``heavy-pole`` changes two things at once: the pole
mass and the start (the kick mirrored and larger, where every measured taught policy falls
within 45 steps). ``heavy-pole-teach-start`` changes the mass alone, from the teaching start,
so the two effects can be told apart.
"""

from __future__ import annotations

from soaprl.task import Scenario
from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
from soaprl.tasks.cartpole.physics import CartPoleParams

_NOMINAL = tuple(float(v) for v in PAPER_INIT_STATES[1])
_BASE = CartPoleParams()


def _scenario(name: str, description: str, init_state: tuple[float, ...], **factors: float) -> Scenario:
    # Masses are scaled from the nominal ones and stored as absolute env options.
    options: dict[str, object] = {"init_state": tuple(init_state)}
    options.update({k: getattr(_BASE, k) * f for k, f in factors.items()})
    return Scenario(name, description, options)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        _scenario("nominal", "the second teaching run's conditions: s0 = [0, 0, 0, -0.6], nominal masses",
                  _NOMINAL),
        _scenario("nominal-run1",
                  "the first teaching run's conditions: s0 = [0, 0, 0, 0.01], nominal masses",
                  tuple(float(v) for v in PAPER_INIT_STATES[0])),
        _scenario("cart-position", "cart starts at x = -2.0 m (near the -2.4 m limit), otherwise nominal",
                  (-2.0, 0.0, 0.0, -0.6)),
        _scenario("cart-velocity", "cart starts moving at xdot = -1.5 m/s, otherwise nominal",
                  (0.0, -1.5, 0.0, -0.6)),
        _scenario("heavy-pole",
                  "pole mass doubled (0.2 kg) AND a new start s0 = [0, 0, 0, 0.8] (the kick mirrored "
                  "and larger): new dynamics and a new start at once",
                  (0.0, 0.0, 0.0, 0.8), masspole=2.0),
        _scenario("heavy-pole-teach-start",
                  "pole mass doubled (0.2 kg) from the teaching start s0 = [0, 0, 0, -0.6]: new "
                  "dynamics only", _NOMINAL, masspole=2.0),
        _scenario("heavy-cart", "cart mass doubled (2 kg); nominal s0", _NOMINAL, masscart=2.0),
    )
}
