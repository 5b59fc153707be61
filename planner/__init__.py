"""Mel's posture-network planner for the KUKA KR 6 R900 sixx with its four-finger hand (MODEL.md 5).

numpy and scipy only (no zenoh, no SAPIEN). Modules, one idea each:
  robot        the kinematic model and collision shapes (twin/assets/robot.urdf or PLATFORM.md)
  kinematics   forward kinematics of every link frame, the geometric Jacobian (vectorised)
  ik           inverse kinematics: closed form for the spherical wrist (sets of goal postures),
               damped least squares from many seeds (straight moves, the wrist singularity)
  grasp        PG / FG hand orientation sets and where the object sits in the hand
  goals        goal posture sets P_G1 (object), P_G2 / P_G3 (targets), straight Cartesian moves
  workspace    what the planner plans around: the perceived scene (object, bridge, targets), the
               cell's table, the perception margins (never a scenario: planner/ imports no twin/)
  geometry     exact capsule / oriented-box overlap tests against axis-aligned boxes
  collision    the workspace's boxes and the forbidden set P_O (scene and self-collision)
  primitive    the F5 transport primitives AT / BT as the compatible set P_F5
  constraint   validity of postures and dense validity of motions (P_F5 minus P_O)
  network      the posture network: sampling, on-disk cache
  wavefront    the wavefront, its backtracking, graph-search oracles
  search       one motion: kNN graph, wavefront, lazy edge checks, refinement
  trajectory   shortcut smoothing, minimum-jerk time parameterisation within the speed limits
  act          covert planning of a whole act with a readable failure reason

Exceptions (planner.errors):
  PlannerError
   +-- PlannerInputError (a ValueError): a malformed argument at a public entry point, named
   +-- RobotModelError: a robot description that cannot be read
   +-- NetworkCacheError: a cached network built for another robot or other parameters
An unreachable goal is not an exception: plan_act returns a failed PlanResult with its reason.
"""
