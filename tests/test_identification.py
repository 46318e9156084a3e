"""Model network identification: sampling, accuracy on a plant it can represent, freezing."""

from __future__ import annotations

import torch

from dhp_torch.identification import identify_model, sample_transitions
from dhp_torch.networks import ModelNet
from tests.helpers import known_answer_plant


def test_sampling_covers_box_and_uncertainty():
    plant = known_answer_plant(uncertainty={"kind": "cos"}, H=[[1.0], [0.0]], E1=[[1.0, 0.0]])
    gen = torch.Generator().manual_seed(0)
    x, x_del, u, x_next = sample_transitions(plant, 5000, 10_000, gen)
    assert x.shape == x_del.shape == (5000, 2) and u.shape == (5000, 1)
    assert x.abs().max() <= 1.5 and x.abs().max() > 1.49 and u.abs().max() <= 3.0
    assert abs(torch.corrcoef(torch.stack((x[:, 0], x_del[:, 0])))[0, 1]) < 0.05  # independent
    # x_next − nominal = F(k)·x1: its ratio to x1 is F(k) = cos k, which must sweep [−1, 1]
    A, _, B = plant.nominal_linear()
    F = (x_next - x @ A.T - u @ B.T)[:, 0] / x[:, 0]
    assert F.min() < -0.99 and F.max() > 0.99


def test_identifies_a_linear_plant_accurately_and_freezes():
    plant = known_answer_plant()
    torch.manual_seed(0)
    net = ModelNet(2, 1, hidden=8)
    report = identify_model(plant, net, torch.Generator().manual_seed(0))  # the defaults: 10 000, 300
    assert report.val_rel_rmse < 0.01  # measured 0.6 % of the signal's RMS
    assert report.samples == 10_000 and report.val_mse > 0
    assert not any(p.requires_grad for p in net.parameters())
    A, Ad, B = plant.nominal_linear()
    x = torch.tensor([[0.5, -0.3]], dtype=torch.float64)
    u = torch.tensor([[0.7]], dtype=torch.float64)
    torch.testing.assert_close(net(x, x, u), x @ A.T + x @ Ad.T + u @ B.T, atol=0.02, rtol=0)
