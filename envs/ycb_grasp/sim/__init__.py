"""The simulated world: objects and their collision geometry, the MuJoCo scene, the gripper, the
camera and its renderer, spawning, the look's randomisation and physics health.

Nothing here knows a task, a controller or an estimator: :class:`ycb_grasp.sim.world.World`
is the state those share (model, data, spawned objects, camera pose) and the operations on it.
"""
