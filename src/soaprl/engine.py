"""The engine version: bumped with every change that alters the numbers soaprl computes.

Results are keyed by what decides their numbers (task, config, reward, seed), but the code
that turns those into numbers changes too: a fixed search rule, a new kernel. Every stored
result records `ENGINE_VERSION`; a results file of another engine version is refused
(or recomputed on request), so numbers of two engines are never mixed in one figure.

``tests/test_engine_version.py`` pins a fingerprint of reference outputs (rollouts, a short
policy search, a teaching run) to this number: changing the numbers without bumping it fails.
"""

#: History: 1 = soaprl 0.1.0; 2 = PoWER's memory admits ties (capped returns no longer freeze
#: the mean), RL runs of every task seeded by SeedSequence(seed, spawn_key=(run,)); 3 = the reuse
#: protocol: RL from a taught policy rolls it out first (its rollout enters the search's memory)
#: and explores with `soaprl.rl.training.REUSE_EXPLORATION` (0.3) of the scratch sigma
#: (runs from scratch and teaching are unchanged); 4 = PoWER's ties judged on the step cap for
#: every reward (``PowerConfig.cap_ties``: a learned reward's capped rollouts tie as the
#: baseline's do; the baseline's numbers are unchanged).
ENGINE_VERSION = 4
