"""Where the training time goes: policy steps per second of each layer, on one batch, in one run.

    python -m controllers.eco_policy.bench [--num-envs 1024] [--seconds 5] [--iterations 3]

For 2 ms and 1 ms physics, with every term on (randomization, pushes, observation noise):

- physics ceiling: plain ``mj_step`` of the training model on standing robots in one thread,
  times the cores this process may use, as policy steps (physics steps / substeps);
- ``mujoco.rollout`` of the whole batch (the environment's own call, constant controls);
- the environment: ``BruceVecEnv.step`` with the policy's inference;
- the whole training iteration (collection and the ECO update with its mirror cost).

It prints the time split of one iteration (physics, observation / reward / resets,
inference, update); the last line reads
``whole loop 2 ms: <N> policy steps/s, ratio <R> of the physics ceiling``.
"""

import sys

from controllers.eco_policy.training.bench import main

if __name__ == "__main__":
    sys.exit(main())
