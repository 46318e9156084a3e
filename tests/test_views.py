"""DHP's default under a delay that changes (``algo.state: null``, Rand[a, b]) or a constant τ ≥ 3:
both views trained, each exactly as its ``algo.state`` trains it, and the one that ranks first on the
identified model kept, in memory and in a run folder that loads, evaluates and resumes as a run of
that view."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch

from dhp_torch import DHP, load
from dhp_torch.api import ADPAgent
from dhp_torch.benchmarks import fresh
from dhp_torch.config import ConfigError
from dhp_torch.dynamics.operating_box import WINDOW_I_MAX_FLOOR
from dhp_torch.dynamics.state import CurrentState, WindowState
from dhp_torch.pipeline.views import VIEWS_DIR, VIEWS_FILE, rank
from dhp_torch.report.jobs import find_jobs, load_job
from tests.test_sized_view import SIZED

RAND = {"a": 1, "b": 3, "seed": 0}  # τ(k) in Rand[1, 3]: Ad ≠ 0 reaches x(k−τ(k)) of a changing τ


def _member(status: str, verified: bool, V: float | None) -> dict:
    return {"status": status, "verification": {"verified": verified, "V_phi": V}}


def test_the_rank_puts_convergence_first_then_the_verification_then_the_cost_on_the_model():
    assert rank(_member("converged", True, 9.0)) < rank(_member("stopped_at_i_max", True, 1.0))
    assert rank(_member("stopped_at_i_max", True, 9.0)) < rank(_member("stopped_at_i_max", False, 1.0))
    assert rank(_member("converged", True, 1.0)) < rank(_member("converged", True, 1.5))
    assert rank(_member("converged", True, None))[2] == math.inf
    ensemble = {"members": [_member("converged", True, v) for v in (1.0, 5.0, 2.0)]}
    assert rank(ensemble) == (0, 0, 2.0)  # the members' median
    one_lost = {"members": [_member("converged", True, 1.0), _member("diverged", False, None)]}
    assert rank(one_lost) == (1, 1, math.inf)


def _timeless(record: dict) -> dict:
    return {k: {**v, "seconds": None} if isinstance(v, dict) else v for k, v in record.items()}


def _networks(agent) -> list[torch.Tensor]:
    return [*agent.critic.state_dict().values(), *agent.action.state_dict().values()]


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """Example 2 under Rand[1, 3], the default view, trained in a run folder (and its two rivals)."""
    run = tmp_path_factory.mktemp("both") / "run"
    agent = DHP("example2", RAND, seed=0, **SIZED).learn(run)
    return agent, run


def test_both_views_are_trained_and_the_first_in_rank_is_kept(both):
    agent, run = both
    assert not agent.run_settings.views  # the kept view's settings: it trained one
    assert agent.run_settings.data_metrics["state_sized"]["state"] == "both"
    record = json.loads((run / VIEWS_FILE).read_text())
    chosen, other = record["chosen"], {"current": "window", "window": "current"}[record["chosen"]]
    assert agent.training["views"] == record
    ranked = {
        v: (record[v]["unconverged"], record[v]["unverified"], record[v]["V_phi"] or math.inf)
        for v in ("current", "window")
    }
    assert ranked[chosen] <= ranked[other]
    assert type(agent.view) is {"current": CurrentState, "window": WindowState}[chosen]
    for view in ("current", "window"):  # each rival a run folder of its own
        assert (run / VIEWS_DIR / view / "networks.pt").is_file()
        assert json.loads((run / VIEWS_DIR / view / "run_config.json").read_text())["algo"]["state"] == view
    assert json.loads((run / "run_config.json").read_text())["algo"]["state"] == chosen


def test_each_view_trains_exactly_as_its_algo_state_and_the_kept_one_is_copied(both, tmp_path):
    agent, run = both
    for view in ("current", "window"):
        given = {
            "state": view,
            **({"algo.critic.linear": True, "i_max_floor": WINDOW_I_MAX_FLOOR} if view == "window" else {}),
        }
        alone = DHP("example2", RAND, seed=0, **SIZED, **given).learn()
        rival = load(run / VIEWS_DIR / view)
        assert all(torch.equal(a, b) for a, b in zip(_networks(alone), _networks(rival), strict=True))
    kept = load(run)
    assert all(torch.equal(a, b) for a, b in zip(_networks(kept), _networks(agent), strict=True))
    assert type(kept.view) is type(agent.view)


def test_the_kept_view_in_memory_is_the_one_of_the_run_folder(both):
    agent, _ = both
    memory = DHP("example2", RAND, seed=0, **SIZED).learn()
    assert memory.training["views"]["chosen"] == agent.training["views"]["chosen"]
    assert all(torch.equal(a, b) for a, b in zip(_networks(memory), _networks(agent), strict=True))
    metrics, _ = memory.evaluate(unverified=True)
    assert math.isfinite(metrics["cost"])


def test_a_resumed_run_goes_on_with_each_view_and_keeps_the_same(both, tmp_path):
    agent, run = both
    again = tmp_path / "run"
    shutil.copytree(run, again)
    shutil.rmtree(again / VIEWS_DIR / "window")  # killed before the window view started
    for name in ("networks.pt", "views.json"):
        (again / name).unlink()
    finished = (again / VIEWS_DIR / "current" / "networks.pt").stat().st_mtime_ns
    resumed = DHP("example2", RAND, seed=0, **SIZED).learn(again, resume=True)
    assert (again / VIEWS_DIR / "current" / "networks.pt").stat().st_mtime_ns == finished  # not trained again
    assert _timeless(resumed.training["views"]) == _timeless(agent.training["views"])
    assert all(torch.equal(a, b) for a, b in zip(_networks(resumed), _networks(agent), strict=True))
    assert (again / VIEWS_FILE).is_file() and (again / "networks.pt").is_file()


def test_a_killed_fallback_run_resumes_with_the_window_and_a_finished_one_is_read(tmp_path):
    """fresh_280 seed 1 (τ = 2, F constant; its paper's view fails on the model): killed after the
    paper's view finished, before the window started, a resume loads the paper's view, trains the
    window and keeps the same as the run that was not killed; the finished run resumed trains nothing."""
    bench = fresh.fresh_benchmark("fresh_280")
    run, again = tmp_path / "run", tmp_path / "again"
    agent = DHP(bench.build(), bench.delay, seed=1).learn(run)
    assert agent.training["views"]["chosen"] == "window"
    shutil.copytree(run, again)
    shutil.rmtree(again / VIEWS_DIR / "window")
    for name in ("networks.pt", "views.json"):
        (again / name).unlink()
    finished = (again / VIEWS_DIR / "current" / "networks.pt").stat().st_mtime_ns
    resumed = DHP(bench.build(), bench.delay, seed=1).learn(again, resume=True)
    assert (again / VIEWS_DIR / "current" / "networks.pt").stat().st_mtime_ns == finished  # not trained again
    assert _timeless(resumed.training["views"]) == _timeless(agent.training["views"])
    assert all(torch.equal(a, b) for a, b in zip(_networks(resumed), _networks(agent), strict=True))
    window = (run / VIEWS_DIR / "window" / "networks.pt").stat().st_mtime_ns
    read = DHP(bench.build(), bench.delay, seed=1).learn(run, resume=True)
    assert (run / VIEWS_DIR / "window" / "networks.pt").stat().st_mtime_ns == window
    assert all(torch.equal(a, b) for a, b in zip(_networks(read), _networks(agent), strict=True))


def test_a_given_view_or_the_paper_sizing_trains_one_view():
    for settings in ({"state": "current"}, {"sizing": "paper"}):
        agent = DHP("example2", RAND, seed=0, **SIZED, **settings)
        assert not agent.run_settings.views
        assert not DHP("example2", 3, seed=0, **SIZED, **settings).run_settings.views  # τ = 3 too
    budget = {k: v for k, v in SIZED.items() if k != "i_max"}  # one constant τ < 3, the budget sized:
    assert DHP("example2", 2, seed=0, **budget).run_settings.views == "fallback"  # the window if it fails
    assert DHP("example2", 2, seed=0, **SIZED).run_settings.views is None  # i_max given: as asked


@pytest.mark.parametrize(
    ("seed", "statuses", "chosen"),
    [(0, ("converged", None), "current"), (1, ("unstable_on_model", "converged"), "window")],
)
def test_at_one_constant_delay_below_three_the_window_trains_only_where_the_papers_view_fails(
    tmp_path, seed, statuses, chosen
):
    """A drawn plant (fresh_280: 1 state, Ad ≠ 0, γ² = 0.1, saturating f, F constant, τ = 2; no period,
    so no clock) with the defaults: seed 0's paper's view converges and is kept, the window never
    trained; seed 1's fails on the model, the window trains, converges and is kept, and the folder
    loads, evaluates and is that view."""
    bench = fresh.fresh_benchmark("fresh_280")
    agent = DHP(bench.build(), bench.delay, seed=seed)
    assert agent.run_settings.views == "fallback"
    agent.learn(tmp_path / "run")
    record = json.loads((tmp_path / "run" / VIEWS_FILE).read_text())
    assert (record["current"]["status"], (record["window"] or {}).get("status")) == statuses
    assert record["chosen"] == chosen and agent.training["views"] == record
    planned = agent.run_settings.data_metrics["uncertainty_sized"]  # the kept view's, as the run sized it
    assert planned["mode"] == "none" and planned["spread"] < planned["threshold"] and "phase" not in planned
    assert (tmp_path / "run" / VIEWS_DIR / "window").exists() == (statuses[1] is not None)
    kept = load(tmp_path / "run", plant=bench.build())
    assert isinstance(kept.view, WindowState if chosen == "window" else CurrentState)
    assert all(torch.equal(a, b) for a, b in zip(_networks(kept), _networks(agent), strict=True))
    metrics, _ = kept.evaluate()
    assert metrics["delay"] == "tau=2" and metrics["settling_time"] is not None


def test_a_constant_delay_of_three_steps_trains_both_views_and_evaluates_the_kept_one(tmp_path):
    """Example 2 at τ = 3 (Ad ≠ 0, no clock): the paper's view leaves out x(k−1), x(k−2), so both views
    train; the kept one is the folder's run, and the CLI's line says why both."""
    agent = DHP("example2", 3, seed=0, **SIZED)
    assert agent.run_settings.views and agent.run_settings.data_metrics["state_sized"]["state"] == "both"
    agent.learn(tmp_path / "run")
    record = json.loads((tmp_path / "run" / VIEWS_FILE).read_text())
    assert agent.training["views"] == record and record["chosen"] in ("current", "window")
    for view in ("current", "window"):
        assert (tmp_path / "run" / VIEWS_DIR / view / "networks.pt").is_file()
    kept = load(tmp_path / "run")
    assert all(torch.equal(a, b) for a, b in zip(_networks(kept), _networks(agent), strict=True))
    metrics, _ = kept.evaluate(unverified=True)
    assert metrics["delay"] == "tau=3" and math.isfinite(metrics["cost"])


def test_an_ensemble_keeps_one_view_for_all_its_members_ranked_over_them():
    agent = DHP("example2", RAND, seed=0, ensemble=2, **SIZED).learn()
    views, members = agent.training["views"], agent.training["members"]
    assert agent.members == 2 and len(members) == 2
    kept = views[views["chosen"]]
    assert kept["unconverged"] == sum(m["status"] != "converged" for m in members)
    assert kept["unverified"] == sum(not (m["verification"] or {}).get("verified") for m in members)
    V = [(m["verification"] or {}).get("V_phi") for m in members]
    assert kept["V_phi"] == (None if None in V else pytest.approx(sum(V) / 2))  # the median of two
    other = views["window" if views["chosen"] == "current" else "current"]
    assert (kept["unconverged"], kept["unverified"]) <= (other["unconverged"], other["unverified"])


def test_a_resume_of_nothing_or_of_another_config_is_one_error_before_a_file_is_touched(both, tmp_path):
    _, run = both
    with pytest.raises(ConfigError, match="no training of both views to resume"):
        DHP("example2", RAND, seed=0, **SIZED).learn(tmp_path / "empty", resume=True)
    again = tmp_path / "again"
    shutil.copytree(run, again)
    (again / "metrics.json").write_text("{}")
    with pytest.raises(ConfigError, match="another configuration"):
        DHP("example2", RAND, seed=0, **{**SIZED, "i_max": 3}).learn(again, resume=True)
    assert (again / "metrics.json").read_text() == "{}"  # the folder as it was


def test_a_report_counts_a_run_of_both_views_once_and_a_killed_one_as_incomplete(both, tmp_path, monkeypatch):
    _, run = both
    sweep = tmp_path / "sweep"
    shutil.copytree(run, sweep / "job0")
    assert find_jobs(sweep) == [sweep / "job0"]  # not its views/current, views/window

    def killed(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(ADPAgent, "_learn", killed)  # the first view's training is killed
    with pytest.raises(KeyboardInterrupt):
        DHP("example2", RAND, seed=0, **SIZED).learn(sweep / "job1")
    assert (sweep / "job1" / "run_config.json").is_file()  # recorded before any view trained
    assert find_jobs(sweep) == [sweep / "job0", sweep / "job1"]
    assert load_job(sweep / "job1").incomplete


def test_a_finished_evaluated_run_resumed_is_only_read(both, tmp_path):
    """resume=True on a run of both views that was trained and evaluated keeps its metrics.json."""
    agent, run = both
    again = tmp_path / "done"
    shutil.copytree(run, again)
    (again / "metrics.json").write_text('{"cost": 1.0}')
    resumed = DHP("example2", RAND, seed=0, **SIZED).learn(again, resume=True)
    assert (again / "metrics.json").read_text() == '{"cost": 1.0}'
    assert resumed.training["views"]["chosen"] == agent.training["views"]["chosen"]
    assert all(torch.equal(a, b) for a, b in zip(_networks(resumed), _networks(agent), strict=True))
