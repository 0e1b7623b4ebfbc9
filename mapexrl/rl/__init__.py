"""MapExRL's learned policies (paper section IV; SPEC section 8) on Stable-Baselines3.

| module | what |
|---|---|
| :mod:`.extractor` | :class:`~.extractor.MapEncoderExtractor`, the map encoder (3 conv + 1 FC, C = 256) |
| :mod:`.training` | the SAC / PPO configurations (paper and quick profiles) and the resumable training loop |
| :mod:`.checkpoints` | atomic checkpoints, the exported policy file (``policy.pt``) and its loader |
| :mod:`.logs` | the TensorBoard scalars of a run as a table |
| :mod:`.agents` | trained policies behind the :class:`~mapexrl.planners.Planner` interface |
| :mod:`.slots` | MapExRL+: union slots, the slot observation, the potential of the dense reward (no torch) |
| :mod:`.plus_nets` | MapExRL+: slot-structured actor, critic and Q-network |
| :mod:`.replay`, :mod:`.plus_learners` | MapExRL+: the replay buffer; SAC and masked double DQN on the slot networks |
| :mod:`.plus` | MapExRL+ / No-Pred+ training (SAC or masked double DQN), validation, ``python -m mapexrl.rl.plus`` |
| :mod:`.plus_agents` | MapExRL+ / No-Pred+ behind the Planner interface |

The observation both the environment and the agents read is built by
:func:`mapexrl.observation.policy_observation`. A policy of your own: an agent class in
:mod:`.agents` (or any :class:`~mapexrl.planners.Planner`) and an entry in
:data:`mapexrl.registry.TRAINED`.
"""
