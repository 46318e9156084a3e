"""Model network identification: sampling, accuracy on a plant it can represent, freezing."""

from __future__ import annotations

import torch

from dhp_torch import DHP
from dhp_torch.models.identification import identify_model, sample_transitions
from dhp_torch.models.networks import ModelNet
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
    (report,) = identify_model(plant, net, torch.Generator().manual_seed(0))  # the defaults: 10 000, 50
    assert report.val_rel_rmse < 0.01  # measured 0.2 % of the signal's RMS
    assert report.samples == 10_000 and report.val_mse > 0
    assert not any(p.requires_grad for p in net.parameters())
    A, Ad, B = plant.nominal_linear()
    x = torch.tensor([[0.5, -0.3]], dtype=torch.float64)
    u = torch.tensor([[0.7]], dtype=torch.float64)
    torch.testing.assert_close(net(x, x, u), x @ A.T + x @ Ad.T + u @ B.T, atol=0.02, rtol=0)


def test_ensemble_identifies_each_member_as_its_own_run():
    """Member j of an ensemble identification equals a plain identification with member j's stream."""
    from dhp_torch.models.identification import IdentificationSettings
    from dhp_torch.models.networks import TanhNet

    plant = known_answer_plant(uncertainty={"kind": "cos"}, H=[[0.1], [0.3]], E1=[[1.0, 0.0]])
    settings = IdentificationSettings(samples=600, iterations=8)
    singles, seeds = [], [3, 4, 5]
    for seed in seeds:
        torch.manual_seed(seed)
        net = ModelNet(2, 1, hidden=6)
        singles.append((net, identify_model(plant, net, torch.Generator().manual_seed(seed), settings)[0]))
    ensemble = TanhNet.stack([ModelNet(2, 1, hidden=6) for _ in seeds])
    for j, seed in enumerate(seeds):  # the same initial weights as the plain runs
        torch.manual_seed(seed)
        for name, p in ModelNet(2, 1, hidden=6).named_parameters():
            getattr(ensemble, name).data[j] = p.data[0]
    reports = identify_model(plant, ensemble, [torch.Generator().manual_seed(s) for s in seeds], settings)
    for j, (net, single) in enumerate(singles):
        assert abs(reports[j].val_mse - single.val_mse) <= 1e-9 * single.val_mse
        for name, p in net.named_parameters():
            torch.testing.assert_close(getattr(ensemble, name)[j], p[0], rtol=1e-7, atol=1e-9)
    assert len({r.val_mse for r in reports}) == 3  # three different models, not one copied


def _trained_with_threads(threads: int) -> tuple[dict, float]:
    """A phase-aware window run of Example 1 (ω learnt, three harmonics: the widest fits) trained under
    ``threads`` torch threads, its networks' weights and J."""
    try:
        agent = DHP("example1", 2, seed=0, state="window", phase=3, i_max=3, threads=threads).learn()
        weights = {
            f"{name}.{k}": v.clone()
            for name in ("model", "critic", "action")
            for k, v in getattr(agent, name).state_dict().items()
        }
        return weights, agent.evaluate()[0]["cost"]
    finally:
        torch.set_num_threads(1)


def test_a_phase_aware_run_is_the_same_on_two_threads():
    """A phase-aware run identifies and iterates on one thread (dhp_torch.core.runtime.one_thread): on
    two, the BLAS splits its wide products and their rounding moved Example 1's default J from 3.5561
    to 3.5443. Its networks are the same to the last bit whatever ``threads`` says."""
    one, J1 = _trained_with_threads(1)
    two, J2 = _trained_with_threads(2)
    assert one.keys() == two.keys() and all(torch.equal(one[k], two[k]) for k in one)
    assert J1 == J2
