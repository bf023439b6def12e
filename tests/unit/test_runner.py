"""The episode runner with doubles: end reasons, errors, privileged stop, lockstep = sequential."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from tests.unit.runner_doubles import GoalSeekingAgent, PlaneSimulator, RaisingAgent, ScriptedAgent, make_episode

from plugnav.config import Config, RunConfig, SimConfig
from plugnav.core import Action
from plugnav.errors import ConfigError
from plugnav.eval.components import Components
from plugnav.eval.evaluation import evaluate
from plugnav.eval.run_folder import read_records
from plugnav.eval.run_summary import read_summary
from plugnav.eval.runner import Slot, run_episode, run_lockstep
from plugnav.testing import PLANE_BACKEND

F, L, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.STOP


PLANE = SimConfig(backend=PLANE_BACKEND)  # the plane's scenes are no embedded houses


def test_stop_ends_the_episode_and_is_recorded() -> None:
    record = run_episode(PlaneSimulator(), ScriptedAgent([F, F, L, S]), make_episode(0), RunConfig(max_steps=50))
    assert record.end_reason == "stopped"
    assert record.stop_called is True
    assert record.steps == 4
    assert record.actions == ("move_forward", "move_forward", "turn_left", "stop")
    # start + one entry per moving action; the stop adds none
    assert len(record.positions) == len(record.headings) == len(record.distances) == 4
    assert record.positions[0] == (0.0, 0.0, 0.0)
    assert record.positions[2] == pytest.approx((0.0, 0.0, -0.5))
    assert record.distances[2] == pytest.approx(((3.0**2) + (2.5**2)) ** 0.5)
    assert record.metrics["path_length"] == pytest.approx(0.5)
    assert record.metrics["success"] == 0.0
    assert record.error is None


def test_step_budget_ends_without_stop() -> None:
    agent = ScriptedAgent([F])
    record = run_episode(PlaneSimulator(), agent, make_episode(0), RunConfig(max_steps=7))
    assert record.end_reason == "max_steps"
    assert record.stop_called is False
    assert record.steps == 7
    assert agent.resets == [("ep0", 7)]  # the agent is told the budget


def test_max_steps_near_goal_is_not_a_success() -> None:
    # Walk to within 3 m of a goal straight ahead, never stop: oracle success but no success.
    episode = make_episode(0, goal_x=0.0, goal_z=-4.0)
    record = run_episode(PlaneSimulator(), ScriptedAgent([F]), episode, RunConfig(max_steps=10))
    assert record.end_reason == "max_steps"
    assert record.metrics["oracle_success"] == 1.0
    assert record.metrics["success"] == 0.0


def test_simulator_error_is_recorded() -> None:
    record = run_episode(PlaneSimulator(fail_on_step=3), ScriptedAgent([F]), make_episode(0), RunConfig())
    assert record.end_reason == "error"
    assert record.stop_called is False
    assert "simulator step" in record.error and "renderer lost its context" in record.error
    assert record.steps == 3  # the decision that could not be carried out is kept
    assert len(record.positions) == 3


def test_model_error_is_recorded() -> None:
    record = run_episode(PlaneSimulator(), RaisingAgent([F], fail_at=2), make_episode(0), RunConfig())
    assert record.end_reason == "error"
    assert record.error.startswith("agent: ConnectionError: model server unreachable")
    assert record.steps == 1
    assert set(record.metrics) >= {"success", "spl", "ndtw", "distance_to_goal"}


def test_reset_error_is_recorded() -> None:
    class BrokenReset(PlaneSimulator):
        def reset(self, episode):  # type: ignore[override]
            raise FileNotFoundError("scene missing.glb")

    record = run_episode(BrokenReset(), ScriptedAgent([F]), make_episode(0), RunConfig())
    assert record.end_reason == "error"
    assert "reset: FileNotFoundError" in record.error
    assert record.steps == 0
    assert record.positions == ((0.0, 0.0, 0.0),)  # metrics still computable from the start


def test_a_failed_reset_scores_the_files_geodesic_not_the_straight_line() -> None:
    class BrokenReset(PlaneSimulator):
        def reset(self, episode):  # type: ignore[override]
            raise FileNotFoundError("scene missing.glb")

    episode = replace(make_episode(0), geodesic_distance=7.5)  # walls make it longer than the 4.2 m line
    record = run_episode(BrokenReset(), ScriptedAgent([F]), episode, RunConfig())
    assert record.metrics["distance_to_goal"] == pytest.approx(7.5)


def test_stop_on_success_ends_within_success_distance() -> None:
    episode = make_episode(0, goal_x=0.0, goal_z=-4.0)
    record = run_episode(PlaneSimulator(), ScriptedAgent([F]), episode, RunConfig(stop_on_success=True))
    assert record.end_reason == "reached_goal"
    assert record.stop_called is True
    assert record.distances[-1] < 3.0 <= record.distances[-2]
    assert record.metrics["success"] == 1.0
    assert record.steps == 5  # 4.0 -> 2.75 m after five forward moves


def test_collisions_are_recorded() -> None:
    sim = PlaneSimulator(wall_x=0.1)
    episode = replace(make_episode(0), start_rotation=(0.0, -(2**-0.5), 0.0, 2**-0.5))  # facing +X
    record = run_episode(sim, ScriptedAgent([F, F, S]), episode, RunConfig())
    assert [d.collided for d in record.decisions] == [True, True, False]
    assert record.metrics["path_length"] == 0.0


def test_frames_reach_the_sink() -> None:
    seen: list[tuple[str, int]] = []

    class Sink:
        def put(self, episode_id, step, rgb):
            seen.append((episode_id, step))

    run_episode(PlaneSimulator(), ScriptedAgent([F, L, S]), make_episode(4), RunConfig(), frame_sink=Sink())
    assert seen == [("ep4", 0), ("ep4", 1), ("ep4", 2)]


def test_lockstep_matches_sequential_and_refills_slots() -> None:
    episodes = [make_episode(i, goal_x=-1.0 - i, goal_z=-2.0) for i in range(5)]
    cfg = RunConfig(max_steps=60)
    sequential = [run_episode(PlaneSimulator(), GoalSeekingAgent(), e, cfg, index=i) for i, e in enumerate(episodes)]
    slots = [Slot(PlaneSimulator(), GoalSeekingAgent()) for _ in range(3)]
    steps: list[int] = []
    batched = list(run_lockstep(slots, list(enumerate(episodes)), cfg, on_step=steps.append))
    assert sorted(r.episode_id for r in batched) == [e.episode_id for e in episodes]
    by_id = {r.episode_id: r for r in batched}
    for record in sequential:
        other = by_id[record.episode_id]
        assert other.positions == record.positions
        assert other.actions == record.actions
        assert other.metrics == record.metrics
        assert other.index == record.index
    assert max(steps) == 3  # three slots were busy at once
    assert sum(steps) == sum(r.steps for r in sequential)


def _components(agent_factory, sims: list[PlaneSimulator] | None = None) -> Components:
    def simulator(config):
        sim = PlaneSimulator()
        if sims is not None:
            sims.append(sim)
        return sim

    return Components(simulator=simulator, model=lambda config: None, agent=lambda c, s, m: agent_factory())


def test_evaluate_writes_a_run_folder_and_resumes(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(4)]
    config = Config(sim=PLANE, run=RunConfig(max_steps=40, save_frames="on"))
    sims: list[PlaneSimulator] = []
    first = evaluate(
        config, tmp_path, episodes=episodes[:2], components=_components(GoalSeekingAgent, sims), command=["t"]
    )
    assert first.ran == 2 and first.skipped == 0
    assert all(sim.closed for sim in sims)
    result = evaluate(config, tmp_path, episodes=episodes, components=_components(GoalSeekingAgent), command=["t"])
    assert result.ran == 2 and result.skipped == 2
    records = read_records(tmp_path)
    assert [r.episode_id for r in records] == ["ep0", "ep1", "ep2", "ep3"]
    summary = read_summary(tmp_path)
    assert summary["episodes"] == 4
    assert summary["success"] == 1.0
    assert summary["end_reasons"] == {"stopped": 4}
    assert summary["tokens_per_step"] == pytest.approx(110.0)
    assert (tmp_path / "frames" / "ep0" / "0.jpg").stat().st_size > 0
    assert len(list((tmp_path / "frames" / "ep3").glob("*.jpg"))) == records[3].steps  # start + moves
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["command"] == ["t"] and saved["config"]["run"]["max_steps"] == 40


def test_evaluate_goes_on_after_errors_and_flags_privileged_runs(tmp_path) -> None:
    config = Config(sim=PLANE, run=RunConfig(max_steps=30, stop_on_success=True, save_frames="off"))

    class FailsOnFirstEpisode(RaisingAgent):
        def reset(self, episode, spec, max_steps):
            super().reset(episode, spec, max_steps)
            self.fail_at = 1 if episode.episode_id == "ep0" else 0

    episodes = [make_episode(0, goal_x=0.0, goal_z=-4.0), make_episode(1, goal_x=0.0, goal_z=-4.0)]
    agent = FailsOnFirstEpisode([F], fail_at=1)
    result = evaluate(config, tmp_path, episodes=episodes, components=_components(lambda: agent))
    assert result.summary["end_reasons"] == {"error": 1, "reached_goal": 1}
    assert result.summary["stop_on_success"] is True
    assert "privileged" in result.summary
    assert not (tmp_path / "frames").exists()


class _LabScoringSimulator(PlaneSimulator):
    """A plane that also scores episodes itself, as habitat-lab does."""

    def __init__(self, *, broken: bool = False) -> None:
        super().__init__()
        self.broken = broken
        self.asked: list[bool] = []

    def backend_metrics(self, *, stopped: bool) -> dict[str, float]:
        self.asked.append(stopped)
        if self.broken:
            raise RuntimeError("measure missing")
        return {"distance_to_goal": 1.5, "success": float(stopped), "spl": 0.5}


def test_backend_metrics_are_recorded_next_to_plugnavs() -> None:
    sim = _LabScoringSimulator()
    agent = ScriptedAgent([Action.MOVE_FORWARD, Action.STOP])
    record = run_episode(sim, agent, make_episode(0), RunConfig())
    assert sim.asked == [True]
    assert record.backend_metrics == {"distance_to_goal": 1.5, "success": 1.0, "spl": 0.5}
    assert type(record).from_json(record.to_json()).backend_metrics == record.backend_metrics


def test_a_failing_backend_measure_keeps_the_record() -> None:
    record = run_episode(_LabScoringSimulator(broken=True), ScriptedAgent([Action.STOP]), make_episode(0), RunConfig())
    assert record.end_reason == "stopped"
    assert record.backend_metrics == {"error": "RuntimeError: measure missing"}


def test_plain_simulators_record_no_backend_metrics() -> None:
    record = run_episode(PlaneSimulator(), ScriptedAgent([Action.STOP]), make_episode(0), RunConfig())
    assert record.backend_metrics == {}


def test_opening_a_run_clears_frames_of_unfinished_episodes_only(tmp_path) -> None:
    from plugnav.eval.evaluation import open_run
    from plugnav.eval.run_folder import RecordWriter, frames_dir

    episodes = [make_episode(0), make_episode(1)]
    config = Config(sim=PLANE, run=RunConfig(max_steps=5))
    open_run(config, tmp_path, episodes=episodes).lock.release()
    finished = run_episode(PlaneSimulator(), ScriptedAgent([S]), episodes[0], config.run)
    with RecordWriter(tmp_path) as writer:
        writer.append(finished)
    for episode in episodes:  # frames on disk for both: the second is from an attempt cut short
        frames_dir(tmp_path, episode.episode_id).mkdir(parents=True)
        (frames_dir(tmp_path, episode.episode_id) / "7.jpg").write_bytes(b"jpeg")
    opened = open_run(config, tmp_path, episodes=episodes)
    opened.lock.release()
    assert [e.episode_id for _, e in opened.todo] == [episodes[1].episode_id]
    assert (frames_dir(tmp_path, episodes[0].episode_id) / "7.jpg").exists()
    assert not frames_dir(tmp_path, episodes[1].episode_id).exists()


def test_retry_errors_runs_the_failed_episodes_again_and_only_them(tmp_path) -> None:
    config = Config(sim=PLANE, run=RunConfig(max_steps=10, save_frames="off"))
    episodes = [make_episode(0), make_episode(1)]
    down = evaluate(config, tmp_path, episodes=episodes, components=_components(lambda: RaisingAgent([S], fail_at=1)))
    assert down.summary["end_reasons"] == {"error": 2}
    kept = evaluate(config, tmp_path, episodes=episodes, components=_components(lambda: ScriptedAgent([S])))
    assert kept.ran == 0  # by default an error is a result like any other
    retried = evaluate(
        replace(config, run=replace(config.run, retry_errors=True)),
        tmp_path,
        episodes=episodes,
        components=_components(lambda: ScriptedAgent([S])),
    )
    assert retried.ran == 2 and retried.summary["end_reasons"] == {"stopped": 2}
    assert sorted(r.episode_id for r in read_records(tmp_path)) == sorted(e.episode_id for e in episodes)


def test_a_larger_limit_extends_a_finished_run_in_the_same_folder(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(4)]
    config = Config(sim=PLANE, run=RunConfig(max_steps=40, save_frames="off", limit=2))
    first = evaluate(config, tmp_path, episodes=episodes[:2], components=_components(GoalSeekingAgent))
    assert first.ran == 2
    more = replace(config, run=replace(config.run, limit=4))
    again = evaluate(more, tmp_path, episodes=episodes, components=_components(GoalSeekingAgent))
    assert (again.ran, again.skipped) == (2, 2)
    assert json.loads((tmp_path / "config.json").read_text())["config"]["run"]["limit"] == 4
    fewer = replace(config, run=replace(config.run, limit=1))
    with pytest.raises(ConfigError, match=r"run\.limit"):
        evaluate(fewer, tmp_path, episodes=episodes[:1], components=_components(GoalSeekingAgent))


def test_a_label_given_on_resume_is_kept(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(2)]
    config = Config(sim=PLANE, run=RunConfig(max_steps=40, save_frames="off"))
    evaluate(config, tmp_path, episodes=episodes[:1], components=_components(GoalSeekingAgent), label="first")
    evaluate(config, tmp_path, episodes=episodes, components=_components(GoalSeekingAgent), label="renamed")
    assert json.loads((tmp_path / "config.json").read_text())["label"] == "renamed"


def test_episode_ids_run_only_the_chosen_episodes_and_rerun_them(tmp_path) -> None:
    episodes = [make_episode(i) for i in range(3)]
    config = Config(sim=PLANE, run=RunConfig(max_steps=40, save_frames="off"))
    evaluate(config, tmp_path, episodes=episodes, components=_components(GoalSeekingAgent))
    before = {r.episode_id: r.started_at for r in read_records(tmp_path)}
    chosen = replace(config, run=replace(config.run, episode_ids="ep1"))
    result = evaluate(chosen, tmp_path, episodes=episodes, components=_components(GoalSeekingAgent))
    assert result.ran == 1
    after = {r.episode_id: r.started_at for r in read_records(tmp_path)}
    assert sorted(after) == ["ep0", "ep1", "ep2"] and after["ep1"] > before["ep1"] and after["ep0"] == before["ep0"]
    with pytest.raises(ConfigError, match=r"run\.episode_ids: not in this run's episodes: nope"):
        evaluate(replace(config, run=replace(config.run, episode_ids="ep0,nope")), tmp_path, episodes=episodes)
