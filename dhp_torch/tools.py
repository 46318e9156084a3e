"""What a trained controller offers beyond its training: analysis, export and linearization.

:class:`ControllerTools` is the part of the agent's face (:class:`~dhp_torch.api.ADPAgent`) that
hands the trained controller to other tools; each method is a call into the module that does the
work (:mod:`dhp_torch.analysis.closed_loop`, :mod:`dhp_torch.export`), so that the agent itself keeps to the
run's stages (learn, predict, evaluate, save, load).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dhp_torch.analysis.closed_loop import AnalysisSettings, agent_closed_loop
from dhp_torch.analysis.stage import analyze
from dhp_torch.exporting.policy import export_agent
from dhp_torch.pipeline.evaluate import action_fitted, require_trained
from dhp_torch.runs.checkpoint import NetworkController


class ControllerTools:
    """The trained controller, its analysis, export and linearization (a mixin of
    :class:`~dhp_torch.api.ADPAgent`)."""

    training: dict | None

    @property
    def controller(self) -> NetworkController:
        """The action network as a Controller, u(k) = û of eq. (27), for :func:`simulate` and the envs."""
        return NetworkController(self.action, self.view, self.algorithm.name, self.action_fitted())

    def action_fitted(self) -> list[bool]:
        """Per member: was the action network fitted? Not when the training stopped after iteration 0
        (which fits only the critic, u_0 = 0 by eq. (8)); such a member's policy is u = 0."""
        return action_fitted(self.training, self.members)

    def analyze(self, out_dir: str | Path | None = None, **settings: Any) -> dict:
        """Stability, robustness and the gap to the clairvoyant bound of the trained controller: the
        analysis.json record of ``python -m dhp_torch.analyze`` (:func:`dhp_torch.analysis.stage.analyze`);
        ``settings``: :class:`~dhp_torch.analysis.closed_loop.AnalysisSettings` fields; with ``out_dir`` also
        analysis.json, .png and .md there."""
        return analyze(self, AnalysisSettings(**settings), out_dir=out_dir)

    def export(self, path: str | Path, format: str = "onnx", **options: Any) -> dict:
        """Write the action network as ONNX (input ``obs``, output ``u``) or TorchScript; the record.

        ``options``: ``member`` (int, or ``"all"`` for an extra leading member axis), ``dtype``
        (``"float64"`` or ``"float32"``), ``check`` (compare with :meth:`predict`, default True).
        See :func:`dhp_torch.exporting.policy.export_agent`.
        """
        return export_agent(self, path, format=format, **options)

    def linearize(self, on: str = "model", tau: int | None = None, member: int = 0, loop: str = "closed"):
        """The delay-augmented closed loop at the origin as a ``control.StateSpace`` (input: a disturbance
        added to u; output: the augmented state). ``on="model"`` or ``"nominal"``; ``loop="open"`` for
        margins. See :func:`dhp_torch.analysis.closed_loop.agent_closed_loop`."""
        require_trained(self.training, "linearize")
        return agent_closed_loop(self, on=on, tau=tau, member=member, loop=loop)
