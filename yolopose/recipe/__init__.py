"""``yolopose recipe``: a checkpoint from an empty folder in one resumable command.

:mod:`~yolopose.recipe.protocol` holds the data splits and their seeds, :mod:`~yolopose.recipe.config`
the declared recipes (data, phases), :mod:`~yolopose.recipe.plan` fits the phases to a time budget,
:mod:`~yolopose.recipe.runner` runs the steps and :mod:`~yolopose.recipe.report` writes the
model-card numbers and the learning curve.
"""
