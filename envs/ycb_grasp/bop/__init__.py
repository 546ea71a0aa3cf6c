"""BOP-format helpers of the dataset writer (``ycb-grasp render-dataset``): ``scene_gt_info``
entries from masks (:mod:`~ycb_grasp.bop.gt_info`), the ``models/`` folder
(:mod:`~ycb_grasp.bop.models`) and extra views of a settled scene (:mod:`~ycb_grasp.bop.views`)."""
