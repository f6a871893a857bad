"""The SAPHARI report's two arm experiments (section 5.2) on the simulated KUKA LWR4.

- :mod:`.goal_refinement`: refine a point-to-point goal by kinesthetic teaching;
- :mod:`.nullspace`: learn an elbow motion in the null space of the end-effector task;
- :mod:`.teaching`: what both are made of: their shared setting, the kinesthetic teaching of the
  end-effector primitive, and one execution of the arm (the arm loop,
  :class:`liveteach.runtime.arm.ArmLoop`, on the simulated arm with the simulated person).
"""
