"""The Franka Panda reaching past a box (paper section 5.1): the task beside its model.

- :mod:`amppi.envs.panda.reach`: the task, :func:`make_reach` and :func:`make_task`
  (``amppi.envs.make("panda_reach")``), the search ranges of the box belief; every
  public name of the modules below is importable from it too.
- :mod:`amppi.envs.panda.costs`: the ``"ours"`` and ``"storm"`` costs.
- :mod:`amppi.envs.panda.model`: the kinematic state and the arm's geometry.
- :mod:`amppi.envs.panda.kinematics`: the arm's forward kinematics in JAX and its
  collision spheres, read from gymnasium-robotics' MJCF.
"""

from amppi.envs.panda.reach import make_task

__all__ = ["make_task"]
