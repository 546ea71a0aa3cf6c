"""Package data of ``ycb_grasp``, importable as ``ycb_grasp.assets``: the MJCF scene (``scene.xml``,
``table.xml``, ``gripper.xml``), the camera picture and the shipped YOLOPose checkpoint
(``checkpoints/``). Code finds these files through :func:`importlib.resources.files`, so they
resolve the same in an editable install (this folder) and in an installed wheel."""
