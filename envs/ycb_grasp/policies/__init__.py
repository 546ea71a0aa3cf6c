"""What acts on the env: the policy protocol and registry (:mod:`~ycb_grasp.policies.api`), the
antipodal grasp planner (:mod:`~ycb_grasp.policies.planner`), the scripted grasp policy
(:mod:`~ycb_grasp.policies.scripted`) and the target-centric interface for learned grasp-mode
policies (:mod:`~ycb_grasp.policies.target_grasp`)."""
