"""The Franka Panda reaching past a box (paper section 5.1): the task beside its model.

- :mod:`amppi.envs.panda.reach`: the task, its costs and :func:`make_task`
  (``amppi.envs.make("panda_reach")``).
- :mod:`amppi.envs.panda.kinematics`: the arm's forward kinematics in JAX and its
  collision spheres, read from gymnasium-robotics' MJCF.
"""

from amppi.envs.panda.reach import make_task

__all__ = ["make_task"]
