"""What acts on the env: the policy protocol and registry (:mod:`~ycb_grasp.policies.api`), the
antipodal grasp planner (:mod:`~ycb_grasp.policies.planner`), the scripted grasp policy
(:mod:`~ycb_grasp.policies.scripted`), the target-centric interfaces for learned policies
(:mod:`~ycb_grasp.policies.target_grasp`, :mod:`~ycb_grasp.policies.clear_grasp`) and the
per-episode log their training keeps (:mod:`~ycb_grasp.policies.episode_log`)."""
