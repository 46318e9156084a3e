"""TensorBoard HParams: a run's flattened config beside its final metrics, comparable across a sweep.

As lightning-hydra-template's ``log_hyperparameters``: the resolved config becomes one scalar per
dotted key, the evaluation metrics become ``hparam/…`` scalars, and the HParams tab of
``tensorboard --logdir outputs/multirun/…`` shows one row per run. Everything goes into the run's
own event file (``SummaryWriter.add_hparams`` would open a sub-run folder per call instead).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError

HPARAM_METRICS = ("settling_time", "steady_state_error_pct", "cost", "diverged", "settled")
"""Keys of metrics.json shown as metrics in the HParams tab, as ``hparam/<key>``."""
TAG_HPARAM = "hparam/{}"
TAG_ITERATIONS = TAG_HPARAM.format("iterations")
"""The number of iterations of a trained controller (``metrics["training"]["iterations"]``)."""

Scalar = bool | int | float | str


def flatten_config(cfg: DictConfig | Mapping) -> dict[str, Scalar]:
    """The resolved config as ``{"plant.horizon": 100, "plant.A": "[[0.0, 1.0], …]", …}``.

    Nested mappings become dotted keys; lists (matrices, x0) become their JSON text, so that one
    value stays one column; ``None`` becomes ``"null"`` (the HParams plugin drops a ``None``). A
    value that cannot be resolved here (``${hydra:…}`` outside a Hydra run) is kept as written.
    """
    flat: dict[str, Scalar] = {}

    def walk(key: str, node) -> None:
        if isinstance(node, DictConfig | Mapping):
            for name in node:
                walk(f"{key}.{name}" if key else str(name), _value(node, name))
        elif isinstance(node, ListConfig | list | tuple):
            flat[key] = json.dumps(_plain(node))
        elif node is None:
            flat[key] = "null"
        elif isinstance(node, bool | int | float | str):
            flat[key] = node
        else:
            flat[key] = str(node)

    walk("", cfg)
    return flat


def _value(node, name):
    """``node[name]`` resolved, or as written when its interpolation cannot be resolved."""
    if not isinstance(node, DictConfig):
        return node[name]
    try:
        return node[name]
    except InterpolationResolutionError:
        return OmegaConf.to_container(node, resolve=False)[name]


def _plain(node):
    if isinstance(node, ListConfig):
        try:
            return OmegaConf.to_container(node, resolve=True)
        except InterpolationResolutionError:
            return OmegaConf.to_container(node, resolve=False)
    return list(node)


def hparam_metrics(metrics: Mapping) -> dict[str, float]:
    """The ``hparam/…`` scalars of a metrics.json: those that are defined (an unsettled t_s is absent)."""
    values = {TAG_HPARAM.format(key): metrics.get(key) for key in HPARAM_METRICS}
    training = metrics.get("training") or {}
    values[TAG_ITERATIONS] = training.get("iterations")
    return {
        tag: float(v)
        for tag, v in values.items()
        if isinstance(v, (bool, int, float)) and math.isfinite(float(v))
    }


def log_hparams(writer, cfg: DictConfig | Mapping, metrics: Mapping, step: int = 0) -> dict[str, float]:
    """Write ``flatten_config(cfg)`` and the final metrics into ``writer``'s own event file.

    Parameters
    ----------
    writer
        A :class:`torch.utils.tensorboard.SummaryWriter` of the run directory.
    cfg
        The run's config (without the ``hydra`` node).
    metrics
        The run's metrics.json dict.
    step
        Global step of the scalars.

    Returns
    -------
    The ``hparam/…`` scalars written. Every ``hparam/…`` tag is declared as a metric column, also
    those a run lacks (an unsettled run has no ``hparam/settling_time``), so that the columns of
    a sweep agree.
    """
    from torch.utils.tensorboard.summary import hparams

    values = hparam_metrics(metrics)
    columns = {TAG_HPARAM.format(key): 0.0 for key in HPARAM_METRICS} | {TAG_ITERATIONS: 0.0}
    experiment, start, end = hparams(flatten_config(cfg), columns)
    file_writer = writer._get_file_writer()  # the run's own event file (reopened if closed)
    for summary in (experiment, start, end):
        file_writer.add_summary(summary, step)
    for tag, value in values.items():
        writer.add_scalar(tag, value, step)
    writer.flush()
    return values
