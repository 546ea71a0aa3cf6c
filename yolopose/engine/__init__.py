"""Running the model: training (:mod:`~yolopose.engine.train`, with run state, distributed set-up and
backbone pretraining), evaluation, checkpoints, ONNX export and loss plots.

Modules are imported on use (nothing here).
"""
