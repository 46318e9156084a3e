"""Labels that say what each row assumes (issue 38, item 1): a phase-aware row names its phase and what
it assumes of F(k); the dual-mode row how its settings were chosen."""

from __future__ import annotations

from dhp_torch.core.labels import DUAL_MODE_CHOICE, PHASE_ASSUMPTION, method_label, run_label
from dhp_torch.report.records import knows


def test_a_phase_aware_label_names_its_phase_and_assumption():
    assert method_label("dhp_window", phase=3) == "dhp/window, phase h=3 (F(k) periodic in k, one clock)"
    assert method_label("dhp_window", phase=0) == "dhp/window"
    metrics = {"controller": "dhp", "training": {"state": {"kind": "window", "phase": 1}}}
    assert run_label(metrics).endswith("phase h=1 (F(k) periodic in k, one clock)")


def test_the_report_says_what_a_phase_aware_row_assumes():
    for scheduled in (False, True):
        text = knows("dhp", phase=3, scheduled=scheduled)
        assert PHASE_ASSUMPTION in text and "absolute step k" in text and "same clock" in text
    assert PHASE_ASSUMPTION not in knows("dhp")


def test_the_dual_mode_row_says_how_its_settings_were_chosen():
    text = knows("dual_mode")
    assert DUAL_MODE_CHOICE in text and "true plant" in text and "weight 10 and radius 0.3" in text


def test_a_phase_aware_figure_panel_names_its_phase(tmp_path):
    """The convergence figure's panel title of a phase-aware training carries its phase label."""
    from dhp_torch.report import find_jobs, load_job
    from dhp_torch.report.figures import _trainings
    from dhp_torch.report.records import records
    from tests.test_report import write_job

    root = tmp_path / "runs"
    write_job(root, "dhp", "tau=2", 0, t_s=13, algo={"critic": {"hidden": 8}, "phase": 3})
    jobs = [load_job(p) for p in find_jobs(root)]
    (training,) = _trainings(jobs, records(jobs))
    assert "phase h=3 (F(k) periodic in k, one clock)" in training["title"]
