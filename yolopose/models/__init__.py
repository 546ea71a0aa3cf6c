"""The YOLOPose network: backbone (EfficientNet-Lite, :func:`~yolopose.models.backbone.build_backbone`),
position encoding, transformer, prediction heads, rotation estimator, box-pooled features, the model
(:class:`~yolopose.models.model.YOLOPose`) and its inference (pre-processing, decoding, box and
translation coding).

Modules are imported on use (nothing here), so ``import yolopose.models.x`` loads only what ``x`` needs.
"""
