"""A run is: source → identify → train → verify → evaluate → analyze → save.

Each stage is one module with a small typed input and output; none reads the Hydra config, which
the edge (:mod:`dhp_torch.pipeline.settings`, the apps, :class:`~dhp_torch.api.ADPAgent`) turns into
settings once:

==========  =====================================  ==================================================
stage       file                                   input → output
==========  =====================================  ==================================================
settings    ``dhp_torch/pipeline/settings.py``     the composed config → :class:`RunSettings`, the algorithm
source      ``dhp_torch/pipeline/source.py``       plant and delay specs or config → :class:`Source`
identify    ``dhp_torch/pipeline/identify.py``     plant, generators, settings → :class:`IdentifiedModel`
train       ``dhp_torch/pipeline/train.py``        trainer, networks, resume state → :class:`Trained`
verify      ``dhp_torch/training/verify.py``       a controller on the model → :class:`Verification`
evaluate    ``dhp_torch/pipeline/evaluate.py``     plant, controller, delay, records → :class:`Evaluation`
analyze     ``dhp_torch/analysis/stage.py``        a trained agent → the analysis record
save        ``dhp_torch/pipeline/save.py``         records, networks, evaluation → the run folder
==========  =====================================  ==================================================

The verification runs inside the loop of Algorithm 1 (:class:`~dhp_torch.training.trainer.ADPTrainer` checks
every iterate), so it is a module of its own below the pipeline; the analysis reads a trained run.
:data:`STAGES` lists every stage's module in run order. Importing this package imports no stage.
"""

from __future__ import annotations

STAGES: tuple[tuple[str, str], ...] = (
    ("source", "dhp_torch.pipeline.source"),
    ("identify", "dhp_torch.pipeline.identify"),
    ("train", "dhp_torch.pipeline.train"),
    ("verify", "dhp_torch.training.verify"),
    ("evaluate", "dhp_torch.pipeline.evaluate"),
    ("analyze", "dhp_torch.analysis.stage"),
    ("save", "dhp_torch.pipeline.save"),
)
"""(stage, module) in the order a run goes through them; the settings come first, at the edge."""
