"""The response models of the API: what /docs shows for every JSON answer.

The status (``GET /api/status``, every control, the event stream's ``data``) is built
once per snapshot (app/snapshot.py); ``Status`` names its fields. Open-ended parts (the
learner's counters, a metrics record) allow extra keys, so a new counter shows up in
the answer before it has a line here.
"""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from core.experiments.controllers import CONTROLLERS
from core.sim.robot import ROBOTS

from ..lessons import Lesson
from ..settings import MODES, WATCH_HZ_RANGE, TrainSettings

RUN_STATES = ("idle", "running", "paused")


class Open(BaseModel):
    """A payload that may carry more keys than the ones named."""

    model_config = ConfigDict(extra="allow")


class Shift(Open):
    step: int = Field(description="primitive step of the shift")
    updates: int = Field(description="Q-updates at the shift")
    to_stage: int = Field(description="the LEM stage shifted to")


class Learner(Open):
    steps: int = Field(description="primitive steps of the learner, summed over its fields")
    updates: int = Field(description="Q-learning updates (state-change steps)")
    attempts: int = Field(description="attempts ended (goal, out or time-out)")
    goals: int = Field(description="attempts that ended in a goal")
    success_recent: float | None = Field(description="goal rate of the recent attempts (null: none yet)")
    recent_n: int = Field(0, description="attempts success_recent is over (the last ones, at most 1000)")
    stage: int = Field(description="current LEM stage (1-based)")
    stages: int = Field(description="LEM stages of the curriculum (0: no curriculum)")
    converged: bool = Field(description="the last stage's shift condition held")
    shifts: list[Shift] = Field(description="the LEM shifts so far")
    delta_q: float | None = Field(description="Delta Q of the last check (Eqn 5; null: none yet)")
    epsilon: float | None = Field(description="epsilon of the last check (Eqn 8; null: none yet)")
    sum_max_q: float = Field(description="sum of max_a Q(s, a) over S1+S2+S3 (paper Fig 8)")
    fields: int = Field(description="fields the learner simulates")


class Field0(Open):
    state: int = Field(description="field 0's state index (0..318)")
    state_label: str = Field(description="the state as the paper writes it, e.g. (C,N) (C,N,Lo)")
    action: int = Field(description="the action index (0..8; -1: none yet)")
    action_label: str | None = Field(description="the action as left and right wheel commands, e.g. FB")
    q: list[float] = Field(description="Q(s, .) of the state, one per action")
    robot_xy: list[float] = Field(description="robot position (m)")
    robot_theta: float = Field(description="robot heading (rad)")
    ball_xy: list[float] = Field(description="ball position (m)")
    attempt_primitives: int = Field(description="primitives of the current attempt")


class Status(Open):
    version: int = Field(description="snapshot number (grows with every snapshot)")
    run_state: Literal[RUN_STATES] = Field(description="idle, running or paused")
    mode: Literal[MODES] = Field(description="watch or fast")
    driver: str = Field(description="learner, or the watch-mode policy that drives")
    tick: int = Field(description="time steps of the driver (33 ms frames)")
    steps: int = Field(description="primitive steps summed over the driver's fields")
    updates: int = Field(description="Q-updates of the driver")
    attempts: int = Field(description="attempts ended")
    goals: int = Field(description="attempts that ended in a goal")
    outs: int = Field(description="attempts that ended with the ball or robot out")
    timeouts: int = Field(description="attempts that timed out")
    success_recent: float | None = Field(description="goal rate of the recent attempts (null: none yet)")
    recent_n: int = Field(0, description="attempts success_recent is over (the driver's last ones, at most 1000)")
    steps_per_s: float = Field(description="primitive steps per second lately")
    learner: Learner = Field(description="the trainer's counters and curriculum")
    field0: Field0 = Field(description="field 0: state, action, Q(s, .), poses")
    settings: TrainSettings = Field(description="the current settings")
    message: str | None = Field(description="the worker's last note (e.g. a step cut short), if any")
    time: float = Field(description="wall-clock time of the snapshot (Unix seconds)")
    watch_hz: float = Field(30.0, description="watch mode: primitives per second now (30: real time)")
    lesson: str | None = Field(None, description="the id of the lesson in progress (null: none)")


class Config(BaseModel):
    viser_port: int | None = Field(description="port of the viser 3-D scene (null: no scene)")
    viser_url: str | None = Field(description="URL of the viser scene, for the dashboard's iframe")
    api_port: int | None = Field(description="port of this API (null: not known, e.g. in tests)")
    snapshot_hz: float = Field(description="fast mode: snapshots per second")
    watch_hz: float = Field(description="watch mode: primitives per second")
    token_required: bool = Field(description="controls, settings and uploads need the server's token")
    viser_controls: bool = Field(description="the viser panel shows controls")
    experiment_settings: list[str] = Field(description="settings whose change starts a new experiment (fresh "
                                                       "Q-table; the run before is saved first)")
    layout_settings: list[str] = Field(description="settings whose change rebuilds the trainer, keeping what it learned")
    live_settings: list[str] = Field(description="settings applied to the running trainer at once")
    run_dir: str | None = Field(description="the run folder: checkpoints and saved runs (null: saved runs in memory)")
    autostart: bool = Field(description="training started when the server came up (else it waits for start)")


class Auth(BaseModel):
    ok: bool = Field(description="the request carried the token (or none is needed)")
    token_required: bool = Field(description="the server has a token")


class QTableJSON(BaseModel):
    version: int = Field(description="version of the Q-table file format")
    labels: list[str] = Field(description="the 319 state labels, in row order")
    actions: list[str] = Field(description="the 9 action labels, in column order")
    q: list[list[float]] = Field(description="Q(s, a): 319 rows of 9")


class Uploaded(BaseModel):
    ok: bool = Field(description="the table was accepted")
    format: Literal["npz", "csv", "json"] = Field(description="the format read from the file")
    sum_max_q: float = Field(description="sum over states of max_a Q(s, a) of the uploaded table")
    status: Status = Field(description="the status after the upload")


class MetricRecord(Open):
    step: int = Field(description="primitive step of the check")
    updates: int = Field(description="Q-updates at the check")
    stage: int = Field(description="LEM stage during the check")
    sum_max_q: float | None = Field(description="sum of max Q over S1+S2+S3 (paper Fig 8)")
    sum_max_q_stage: float | None = Field(description="sum of max Q over the current stage's set")
    delta_q: float | None = Field(description="Delta Q on the stage's set (Eqn 5; null: first check)")
    delta_q_all: float | None = Field(description="Delta Q over S1+S2+S3 (null: first check)")
    epsilon: float | None = Field(description="epsilon of Eqn 8 (null: first check)")
    shifted: bool | None = Field(description="LEM shifted to the next stage at this check")
    attempts: int | None = Field(description="attempts ended by then")
    success_recent: float | None = Field(description="goal rate of the recent attempts")


class Metrics(BaseModel):
    columns: list[str] = Field(description="the record's columns, in CSV order")
    count: int = Field(description="records in this answer")
    total: int = Field(description="records kept in all (before thinning to max_points)")
    shifts: list[Shift] = Field(description="the LEM shifts so far")
    stages: int = Field(description="LEM stages of the curriculum")
    metrics: list[MetricRecord] = Field(description="the records, in step order")


def content(media_type: str, binary: bool = False) -> dict:
    """``responses={200: content(...)}`` of a route that answers with a file or a stream."""
    schema = {"type": "string", "format": "binary"} if binary else {"type": "string"}
    return {"content": {media_type: {"schema": schema}}}


class RunInfo(Open):
    id: str = Field(description="the saved run's id (its folder under <run-dir>/runs/)")
    saved: str = Field(description="when it was saved (ISO 8601)")
    reason: str = Field(description="what replaced it: a reset, a new experiment (the settings named), an upload")
    label: str = Field(description="its settings in a few words")
    settings: TrainSettings = Field(description="its settings")
    steps: int = Field(description="primitive steps it had trained")
    updates: int = Field(description="its Q-updates")
    stage: int = Field(description="its LEM stage when saved")
    stages: int = Field(description="LEM stages of its curriculum")
    shifts: list[Shift] = Field(description="its LEM shifts")
    checks: int = Field(description="records of its learning curve")
    files: list[str] = Field(description="its files: GET /api/runs/{id}/{file}")


class Runs(BaseModel):
    runs: list[RunInfo] = Field(description="the saved runs, oldest first")
    folder: str | None = Field(description="where they are (null: in memory only, no run folder)")


START_NAMES = ("paper", "seen", "lem", "anywhere")


class EvaluateRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    controller: Literal[CONTROLLERS] = Field(
        "learned", description="learned: the learner's current Q-table, greedy; servo1, servo2, fuzzy: the paper's "
                               "baselines (Sec. 7); random")
    episodes: int = Field(200, ge=1, le=5000, description="attempts, each from its own start")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="seed of the start set (the same starts for every controller)")
    starts: Literal[START_NAMES] = Field("paper", description="the start set (core.experiments.evaluate: paper = ball "
                                                              "and goal in view, robot within 30 deg of behind the ball)")
    table: str = Field("learner", max_length=40, description="whose Q-table 'learned' follows: the learner's, or a "
                                                             "lesson comparison run's label (GET /api/lessons/current)")
    robot: Literal[ROBOTS] | None = Field(None, description="evaluate on this robot preset (null: the run's)")
    trajectories: int = Field(0, ge=0, le=5, description="the first attempts whose paths come with the result")
    label: str | None = Field(None, max_length=40, description="a name for the result (default: the controller)")


class Trail(BaseModel):
    robot: list[list[float]] = Field(description="the robot's centre, [x, y] in m, every 2nd primitive")
    ball: list[list[float]] = Field(description="the ball's centre, [x, y] in m, at the same times")
    outcome: Literal["goal", "out", "timeout"] = Field(description="how the attempt ended")


class EvaluationResult(Open):
    controller: str = Field(description="the controller evaluated")
    episodes: int = Field(description="attempts")
    goals: int = Field(description="attempts that ended in a goal")
    success_rate: float | None = Field(description="goals / episodes (Table 2's success rate)")
    ci95: list[float | None] = Field(description="Wilson's 95% interval of the success rate")
    mean_steps: float | None = Field(description="mean state steps (actions) of the successful attempts (Table 2)")
    mean_time_steps: float | None = Field(description="mean primitives (33 ms) of the successful attempts")
    at_steps: int = Field(description="the learner's steps when its table was taken")
    label: str | None = Field(None, description="the result's name (the request's label, or the controller)")
    table: str | None = Field(None, description="whose Q-table was followed: learner or a comparison run")
    robot: str | None = Field(None, description="the robot preset evaluated on")
    trails: list[Trail] = Field([], description="the paths of the first attempts, as asked (trajectories)")


class EvaluationState(BaseModel):
    state: Literal["idle", "running", "done", "failed"] = Field(description="the evaluation's state")
    request: dict | None = Field(description="what is (or was last) evaluated, with the run's mapper, noise, robot")
    result: EvaluationResult | None = Field(description="the last result (null: none yet, or running)")
    error: str | None = Field(description="why the last one failed, if it did")
    seconds: float | None = Field(description="how long it has run (or ran)")
    history: list[EvaluationResult] = Field(description="the last finished evaluations, oldest first")


class Pace(BaseModel):
    model_config = ConfigDict(extra="forbid")

    watch_hz: float = Field(ge=WATCH_HZ_RANGE[0], le=WATCH_HZ_RANGE[1],
                            description="watch mode: primitives per second (30: real time)")


class StageSet(BaseModel):
    name: str = Field(description="S1, S2 ...")
    description: str = Field(description="what its states have in common")
    states: list[int] = Field(description="its state indices")


class Spaces(BaseModel):
    n_states: int = Field(description="319 (paper 4.1a)")
    ball: list[str] = Field(description="the 11 ball sub-states, rows of the heatmap: state = ball * 29 + goal")
    goal: list[str] = Field(description="the 29 goal sub-states, columns of the heatmap")
    labels: list[str] = Field(description="the 319 state labels")
    actions: list[str] = Field(description="the 9 actions (left wheel, right wheel: F forward, S stop, B back)")
    curricula: dict[str, list[StageSet]] = Field(description="each curriculum's start sets S_1 .. S_m (paper 5.2, 6.1)")


class Place(BaseModel):
    model_config = ConfigDict(extra="forbid")

    robot: tuple[float, float, float] = Field(description="the robot's centre x, y (m, field centred at 0, the goal "
                                                          "on y = +1.5) and heading theta (rad, 0: facing +x)")
    ball: tuple[float, float] = Field(description="the ball's centre x, y (m)")


class LessonBrief(BaseModel):
    id: str = Field(description="its id: /?lesson=ID opens it")
    title: str = Field(description="its title")
    section: str = Field(description="the paper's section, table or figure")
    summary: str = Field(description="the argument in one sentence")


class Lessons(BaseModel):
    lessons: list[LessonBrief] = Field(description="every lesson, in order")


class ComparisonInfo(BaseModel):
    label: str = Field(description="its name (the curve's legend, an evaluation's table)")
    note: str = Field(description="what it stands for")
    settings: dict = Field(description="its settings that differ from the lesson run's")
    learner: Learner = Field(description="its counters and curriculum, as status.learner")


class CurrentLesson(BaseModel):
    lesson: Lesson | None = Field(description="the lesson in progress, whole (null: none)")
    comparisons: list[ComparisonInfo] = Field(description="its comparison runs, trained alongside in fast mode")


class LessonStarted(BaseModel):
    lesson: Lesson = Field(description="the lesson now in progress, whole")
    status: Status = Field(description="the status after loading it (idle at step 0: press start)")
