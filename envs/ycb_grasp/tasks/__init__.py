"""Task rules: what an episode spawns, its target, reward and success. ``pick``
(:mod:`ycb_grasp.tasks.pick`) is the task of ``YCBGrasp-v0``."""
