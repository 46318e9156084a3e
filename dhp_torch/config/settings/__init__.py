"""One settings class per config group: each field's default and one-line meaning
(:func:`~dhp_torch.config.settings.keys.key`) beside the check of its value (``__post_init__``).

The schema (:mod:`dhp_torch.config.schema`) builds the ``train`` config's tree from these classes, so the
default a run uses, the meaning ``--help`` and docs/config.md print, and the check a user's value
meets are written once. The stages take the built settings, never the config.

Modules
-------
keys
    :func:`~dhp_torch.config.settings.keys.key` and ``group``: a field's default and meaning.
trainer
    ``trainer.*``: :class:`~dhp_torch.config.settings.trainer.TrainerSettings`.
verify
    ``verify.*``: :class:`~dhp_torch.config.settings.verify.VerifySettings`.
model
    ``model.*``: :class:`~dhp_torch.config.settings.model.IdentificationSettings`.
sizing
    The top-level ``sizing``: the box and budget a user has not given, from the plant or the paper's.
analysis
    The ``analyze`` app's keys: :class:`~dhp_torch.config.settings.analysis.AnalysisSettings`.
"""
