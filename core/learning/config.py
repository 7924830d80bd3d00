"""``TrainConfig``: every knob of a training run, each field with its type, default and a
one-line docstring. The ``lemsoccer train`` flags and the dashboard's settings model are
generated from these fields (``config_fields``), so a parameter is declared once."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from core.learning.lem import CURRICULA, Curriculum
from core.learning.runner import ACTION_MODES
from core.params import LearningParams, field_docs
from core.perception.factory import MAPPERS, NOISES
from core.sim.robot import ROBOTS


@dataclass
class TrainConfig:
    curriculum: str = "lem-goal-size"
    "lem-goal-size (paper Fig 8), lem-ball-position (Fig 9) or none (starts anywhere)."
    steps: int = 12_000_000
    "Budget in primitive steps of 33 ms, summed over fields (the paper's time axis in Fig 8)."
    seed: int = 0
    "Seed of the one random generator (starts and random actions)."
    fields: int = 2048
    "Fields simulated side by side in one pymunk Space."
    mapper: str = "geometric"
    "geometric (exact projection) or vision (OpenCV image)."
    noise: str = "none"
    "Sensor noise preset: none or paper (Section 7b)."
    delay_frames: int = 0
    "Sensor delay in frames (paper 7b: 2)."
    robot: str = "ideal"
    "The real robot's effects: ideal (none), real (all: camera image, noise with lasting transmitter errors, 2 frames of delay, eccentric ball, unequal wheels) or one of them alone (paper 6.2, 7)."
    alpha: float = LearningParams.alpha
    "Learning rate of Eqn 3."
    gamma: float = LearningParams.gamma
    "Discount factor (paper 4.1c: 0.8)."
    dt: int = LearningParams.dt
    "LEM check interval, in state-change steps (paper 6.1: 3000)."
    stop_after: int | None = None
    "Partial knowledge: stay in S_j after stage j (paper Fig 8 dotted lines); None: all stages."
    explore_epsilon: float = 1.0
    "Behaviour policy: probability of a random action (1.0 = random, as LEM step 4 says)."
    workers: int = 1
    "Processes that simulate fields (1: all in this process; 2 uses both cores of this machine)."
    chunk: int = 16
    "With workers > 1: primitives each worker simulates between two exchanges with the learner."
    metrics_cap: int = 20000
    "At most this many metric records are kept in memory (older ones are thinned)."
    checkpoint_every: int = 0
    "Checkpoint every this many primitive steps (0: never); part of the run, as each one rebuilds the world."
    actions: str = "state-change"
    "state-change (paper 4.2: a primitive repeats until the state changes) or primitive (one 33 ms primitive per action, Eqn 3 per primitive: Fig 3's deviation problem)."

    def validate(self) -> "TrainConfig":
        for name, choices in (("curriculum", CURRICULA), ("mapper", MAPPERS), ("robot", ROBOTS),
                              ("actions", ACTION_MODES), ("noise", NOISES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {', '.join(choices)}")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError("alpha must be in (0, 1]")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError("gamma must be in (0, 1)")
        if self.dt < 1:
            raise ValueError("dt must be at least 1")
        if self.steps < 0:
            raise ValueError("steps must be non-negative")
        if not 1 <= self.fields <= 65536:
            raise ValueError("fields must be in 1..65536")
        if self.delay_frames < 0 or self.delay_frames > 30:
            raise ValueError("delay_frames must be in 0..30")
        if not 1 <= self.workers <= 64 or self.workers > self.fields:
            raise ValueError("workers must be in 1..64 and at most fields")
        if self.chunk < 1:
            raise ValueError("chunk must be at least 1")
        if self.checkpoint_every < 0:
            raise ValueError("checkpoint_every must be non-negative (0: no checkpoints)")
        if not 0.0 <= self.explore_epsilon <= 1.0:
            raise ValueError("explore_epsilon must be in [0, 1]")
        if self.stop_after is not None and self.curriculum == "none":
            raise ValueError("stop_after needs a LEM curriculum")
        Curriculum(self.curriculum, self.alpha, self.gamma, self.dt, self.stop_after)
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown settings: {', '.join(sorted(unknown))}")
        return cls(**d).validate()

    def worker_sizes(self) -> list[int]:
        """Fields per worker process: as even as possible, the first ones one more."""
        w = self.workers
        return [self.fields // w + (1 if i < self.fields % w else 0) for i in range(w)]

    @classmethod
    def from_state(cls, meta: dict) -> "TrainConfig":
        """The config a checkpoint's state was made with (validated); ValueError if malformed."""
        d = meta.get("config") if isinstance(meta, dict) else None
        if not isinstance(d, dict):
            raise ValueError("checkpoint has no config")
        try:
            return cls.from_dict(d)
        except TypeError as exc:
            raise ValueError(f"checkpoint config malformed ({exc})") from None


FIELD_DOCS = field_docs(TrainConfig)


def config_fields() -> list:
    """(name, type, default, docstring) of every TrainConfig field, in order."""
    return [(f.name, f.type, f.default, FIELD_DOCS.get(f.name, "")) for f in fields(TrainConfig)]
