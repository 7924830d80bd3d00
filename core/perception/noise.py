"""Sensor noise and delay of paper Section 7b, for any state mapper.

The paper names what went wrong on the real robot:

* edges not found (7b-1): "the edges of the ball and/or the goal were often not
  detected"; "most of the incorrect mappings occur when the size of the ball is
  misjudged as smaller due to failures in edge detection" (6.2). Here a missed
  edge cuts a share of the region off one side: the ball looks smaller and its
  centre moves away from the lost side; one side of the goal looks shorter, which
  turns its orientation and may shrink its size;
* phantom edges (7b-1): "phantom edges were sometimes detected": a region that is
  not there, where the object is lost, or an edge that enlarges the real region;
* the transmitter (6.2): "due to the noise of the transmitter, completely
  incorrect mappings occur at the ratio of 15%": the frame is garbage and the
  state is wrong in both its ball and its goal sub-state;
* delay (7b-2): "a delay of at least two video frames": the state the robot acts
  on is that of ``delay_frames`` frames ago.

Edges and phantoms act on the mapper's features, before ``classify``, so the
lost-into-left/right memory follows what was (mis)seen; the transmitter replaces
the state after it; the delay line holds the final states. Every draw comes from
the ``numpy.random.Generator`` passed in.

``NOISE_PRESETS["paper"]`` is tuned so that along random-policy rollouts
(``mapping_rates``) about 60% of frames are mapped completely correctly and about
15% completely wrongly, the figures of paper 6.2 / Table 1. The paper's delay is
``PAPER_DELAY_FRAMES`` (preset ``"paper+delay"``, or ``delay_frames=2``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from core.perception.mapper import classify
from core.spaces import states as S

PAPER_DELAY_FRAMES = 2
"Paper 7b-2: one frame for image acquisition and one for image processing."


@dataclass(frozen=True)
class NoiseParams:
    ball_edge_miss: float = 0.0
    "Probability per frame, when the ball is seen, that part of its edge is not found."
    ball_shrink: tuple[float, float] = (0.45, 0.85)
    "The ball's apparent diameter is multiplied by a uniform draw from this range."
    goal_edge_miss: float = 0.0
    "Probability per frame, when the goal is seen, that one side's edge is partly missed."
    goal_shrink: tuple[float, float] = (0.55, 0.9)
    "That side's apparent height is multiplied by a uniform draw from this range."
    phantom: float = 0.0
    "Probability per frame and object of a phantom region (a lost object seen, or a seen one enlarged)."
    transmitter: float = 0.0
    "Probability per frame that the image is garbage: a state wrong in both ball and goal."
    transmitter_persist: float = 0.0
    "Probability that a garbage frame is followed by another (then ``transmitter`` is the onset rate)."
    delay_frames: int = 0
    "Sensor delay in frames (paper 7b-2: 2)."

    @property
    def active(self) -> bool:
        return bool(self.ball_edge_miss or self.goal_edge_miss or self.phantom or self.transmitter
                    or self.delay_frames)


NOISE_PRESETS: dict[str, NoiseParams] = {
    "none": NoiseParams(),
    # tuned with mapping_rates(): ~60% completely correct, ~15% completely wrong (paper 6.2)
    "paper": NoiseParams(ball_edge_miss=0.35, goal_edge_miss=0.3, phantom=0.005, transmitter=0.13),
}
NOISE_PRESETS["paper+delay"] = replace(NOISE_PRESETS["paper"], delay_frames=PAPER_DELAY_FRAMES)


def resolve_noise(noise, delay_frames: int | None = None) -> NoiseParams:
    """A NoiseParams from a preset name, a NoiseParams or None; a nonzero
    ``delay_frames`` replaces the preset's delay."""
    if noise is None:
        params = NOISE_PRESETS["none"]
    elif isinstance(noise, NoiseParams):
        params = noise
    elif noise in NOISE_PRESETS:
        params = NOISE_PRESETS[noise]
    else:
        raise ValueError(f"unknown noise {noise!r}; choose one of {', '.join(NOISE_PRESETS)}")
    if delay_frames:
        if int(delay_frames) < 0:
            raise ValueError("delay_frames must be >= 0")
        params = replace(params, delay_frames=int(delay_frames))
    return params


class NoiseModel:
    """The noise and delay of N fields: ``states(features, idx, memories, sp)`` does
    perturb -> classify -> transmitter -> delay line."""

    def __init__(self, n_fields: int, noise=None, delay_frames: int | None = None,
                 rng: np.random.Generator | None = None, camera=None):
        self.n = int(n_fields)
        self.params = resolve_noise(noise, delay_frames)
        # a run is reproducible from its seed: without a generator, seed 0
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.half_w = (camera.width if camera is not None else 80) / 2.0
        k = self.params.delay_frames
        self._line = np.zeros((k + 1, self.n), dtype=np.int64)  # oldest first
        self._empty = np.ones(self.n, dtype=bool)
        self._garbage = np.zeros(self.n, dtype=bool)  # last frame was garbage (persistent transmitter)

    def reset(self, idx) -> None:
        """Fields idx start a new attempt: their delay line refills with the next state."""
        idx = np.atleast_1d(np.asarray(idx))
        self._empty[idx] = True
        self._garbage[idx] = False

    def perturb(self, feat: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Missed and phantom edges on a copy of the features."""
        p, rng = self.params, self.rng
        if not (p.ball_edge_miss or p.goal_edge_miss or p.phantom):
            return feat
        out = {k: np.array(v, copy=True) for k, v in feat.items()}
        n = out["ball_seen"].shape[0]
        bseen, gseen = out["ball_seen"], out["goal_seen"]
        bx, bd = out["ball_x"], out["ball_d"]
        gx, gh, go = out["goal_x"], out["goal_h"], out["goal_o"]

        if p.ball_edge_miss:
            hit = bseen & (rng.random(n) < p.ball_edge_miss)
            factor = rng.uniform(*p.ball_shrink, n)
            side = np.where(rng.random(n) < 0.5, -1.0, 1.0)  # the side whose edge is lost
            lost = bd * (1.0 - factor)
            bx[:] = np.where(hit, bx - side * lost / (2.0 * self.half_w), bx)  # centre moves half the lost width
            bd[:] = np.where(hit, bd * factor, bd)
        if p.goal_edge_miss:
            hit = gseen & (rng.random(n) < p.goal_edge_miss)
            factor = rng.uniform(*p.goal_shrink, n)
            hL, hR = _goal_sides(gh, go)
            left = rng.random(n) < 0.5
            hL = np.where(hit & left, hL * factor, hL)
            hR = np.where(hit & ~left, hR * factor, hR)
            hmax = np.maximum(hL, hR)
            gh[:] = np.where(hit, hmax, gh)
            go[:] = np.where(hit, (hR - hL) / np.where(hmax > 0, hmax, 1.0), go)
        if p.phantom:
            for seen, x, size, lo, hi in ((bseen, bx, bd, 3.0, 30.0), (gseen, gx, gh, 5.0, 45.0)):
                hit = rng.random(n) < p.phantom
                appear = hit & ~seen  # a region where the object is lost
                grow = hit & seen     # an edge that joins the real region
                x[:] = np.where(appear, rng.uniform(-1.0, 1.0, n), x)
                size[:] = np.where(appear, rng.uniform(lo, hi, n),
                                   np.where(grow, size * rng.uniform(1.1, 1.6, n), size))
                if size is gh:
                    go[:] = np.where(appear, rng.uniform(-0.3, 0.3, n), go)
                seen |= appear
        return out

    def transmit(self, states: np.ndarray, idx=None) -> np.ndarray:
        """With probability ``transmitter`` a state wrong in both sub-states; with
        ``transmitter_persist``, a garbage frame is followed by another with that probability."""
        p, rng = self.params.transmitter, self.rng
        if not p:
            return states
        n = states.shape[0]
        if self.params.transmitter_persist:
            sel = np.arange(self.n) if idx is None else np.atleast_1d(np.asarray(idx))
            u = rng.random(n)
            hit = np.where(self._garbage[sel], u < self.params.transmitter_persist, u < p)
            self._garbage[sel] = hit
        else:
            hit = rng.random(n) < p
        if not hit.any():
            return states
        ball, goal = S.decode(states)
        # uniform over the other sub-states: shift by 1..N-1 modulo N
        wrong_ball = (ball + rng.integers(1, S.N_BALL, n)) % S.N_BALL
        wrong_goal = (goal + rng.integers(1, S.N_GOAL, n)) % S.N_GOAL
        return np.where(hit, wrong_ball * S.N_GOAL + wrong_goal, states)

    def delay(self, states: np.ndarray, idx=None) -> np.ndarray:
        """Push this frame's states; return those of ``delay_frames`` frames ago."""
        if self.params.delay_frames == 0:
            return states
        sel = np.arange(self.n) if idx is None else np.atleast_1d(np.asarray(idx))
        line = self._line
        empty = self._empty[sel]
        if empty.any():
            line[:, sel[empty]] = states[empty]  # a new attempt: as if it had been here all along
            self._empty[sel[empty]] = False
        line[:-1, sel] = line[1:, sel]
        line[-1, sel] = states
        return line[0, sel].copy()

    def states(self, feat, idx, ball_memory, goal_memory, sp):
        """(states, perturbed features); updates the memories in place."""
        noisy = self.perturb(feat)
        out = classify(noisy, ball_memory, goal_memory, sp)
        out = self.transmit(out, idx)
        return self.delay(out, idx), noisy


    # -------------------------------------------- one field in scalar Python
    # The methods above for field i alone, on Python floats, with the same draws from the
    # generator in the same order (every draw is made, hit or not, as above) and the same
    # arithmetic: tests/test_scalar_mapper.py holds each equal to its array twin.

    def perturb_one(self, feat: list) -> list:
        """``perturb`` of one field's features, the list ``core.perception.scalar.FEATURES``."""
        p, rng = self.params, self.rng
        if not (p.ball_edge_miss or p.goal_edge_miss or p.phantom):
            return feat
        bseen, bx, bd, gseen, gx, gh, go = feat
        if p.ball_edge_miss:
            hit = rng.random() < p.ball_edge_miss and bseen
            factor = rng.uniform(*p.ball_shrink)
            side = -1.0 if rng.random() < 0.5 else 1.0
            lost = bd * (1.0 - factor)
            if hit:
                bx, bd = bx - side * lost / (2.0 * self.half_w), bd * factor
        if p.goal_edge_miss:
            hit = rng.random() < p.goal_edge_miss and gseen
            factor = rng.uniform(*p.goal_shrink)
            hL, hR = (gh * (1.0 - go), gh) if go >= 0 else (gh, gh * (1.0 + go))  # _goal_sides
            left = rng.random() < 0.5
            if hit:
                if left:
                    hL = hL * factor
                else:
                    hR = hR * factor
                gh = max(hL, hR)
                go = (hR - hL) / (gh if gh > 0 else 1.0)
        if p.phantom:
            hit = rng.random() < p.phantom
            x, size, grow = rng.uniform(-1.0, 1.0), rng.uniform(3.0, 30.0), rng.uniform(1.1, 1.6)
            if hit:
                bx, bd, bseen = (bx, bd * grow, bseen) if bseen else (x, size, True)
            hit = rng.random() < p.phantom
            x, size, grow, orient = (rng.uniform(-1.0, 1.0), rng.uniform(5.0, 45.0), rng.uniform(1.1, 1.6),
                                     rng.uniform(-0.3, 0.3))
            if hit:
                gx, gh, go, gseen = (gx, gh * grow, go, gseen) if gseen else (x, size, orient, True)
        return [bseen, bx, bd, gseen, gx, gh, go]

    def transmit_one(self, state: int, i: int = 0) -> int:
        """``transmit`` of field i's state."""
        p, rng = self.params.transmitter, self.rng
        if not p:
            return state
        u = rng.random()
        if self.params.transmitter_persist:
            hit = u < self.params.transmitter_persist if self._garbage[i] else u < p
            self._garbage[i] = hit
        else:
            hit = u < p
        if not hit:
            return state
        ball, goal = divmod(state, S.N_GOAL)
        wrong_ball = (ball + int(rng.integers(1, S.N_BALL))) % S.N_BALL
        wrong_goal = (goal + int(rng.integers(1, S.N_GOAL))) % S.N_GOAL
        return wrong_ball * S.N_GOAL + wrong_goal

    def delay_one(self, state: int, i: int = 0) -> int:
        """``delay`` of field i's state."""
        k = self.params.delay_frames
        if k == 0:
            return state
        line = self._line
        if self._empty[i]:
            line[:, i] = state
            self._empty[i] = False
        for j in range(k):
            line[j, i] = line[j + 1, i]
        line[k, i] = state
        return int(line[0, i])

    def state_one(self, feat: list, memory: list, classifier, i: int = 0) -> int:
        """``states`` of field i: features (a list) -> state; ``classifier.classify(feat,
        memory)`` (``core.perception.scalar.Projector``) updates the memory [ball, goal]."""
        state = classifier.classify(self.perturb_one(feat), memory)
        return self.delay_one(self.transmit_one(state, i), i)


def _goal_sides(goal_h, goal_o):
    """The two side heights (left, right) from goal_h = max and goal_o = (hR - hL) / max."""
    hR = np.where(goal_o >= 0, goal_h, goal_h * (1.0 + goal_o))
    hL = np.where(goal_o >= 0, goal_h * (1.0 - goal_o), goal_h)
    return hL, hR


def store_features(last, feat, idx, n):
    """``last_features`` after mapping fields idx (None: all): the features of every
    field as last measured, so field i's entry is always field i's."""
    if idx is None or last is None:
        if idx is None:
            return feat
        last = {k: np.zeros(n, dtype=v.dtype) for k, v in feat.items()}
    for k, v in feat.items():
        if k in last:
            last[k][idx] = v
    return last


class NoisyMapper:
    """Any mapper (geometric or vision) with the noise and delay of paper 7b.

    Same interface as the mapper it wraps; ``map_poses`` stays noise-free (it serves
    to pick start states). ``name`` is the wrapped mapper's."""

    def __init__(self, base_mapper, noise=None, delay_frames: int | None = None,
                 rng: np.random.Generator | None = None):
        self.base = base_mapper
        self.name = base_mapper.name
        self.n = base_mapper.n
        self.sp = base_mapper.sp
        self.noise = NoiseModel(self.n, noise, delay_frames, rng)
        self.ball_memory = np.ones(self.n, dtype=np.int8)
        self.goal_memory = np.ones(self.n, dtype=np.int8)
        self.last_features: dict[str, np.ndarray] | None = None

    def features(self, robot_xy, robot_theta, ball_xy):
        return self.base.features(robot_xy, robot_theta, ball_xy)

    def reset(self, world, idx) -> None:
        idx = np.atleast_1d(np.asarray(idx))
        self.base.reset(world, idx)
        self.ball_memory[idx] = self.base.ball_memory[idx]
        self.goal_memory[idx] = self.base.goal_memory[idx]
        self.noise.reset(idx)

    def map(self, world, idx=None) -> np.ndarray:
        sel = slice(None) if idx is None else np.atleast_1d(np.asarray(idx))
        feat = self.base.features(world.robot_xy[sel], world.robot_theta[sel], world.ball_xy[sel])
        bm, gm = self.ball_memory[sel], self.goal_memory[sel]
        out, noisy = self.noise.states(feat, None if idx is None else sel, bm, gm, self.sp)
        self.ball_memory[sel], self.goal_memory[sel] = bm, gm
        self.last_features = store_features(self.last_features, noisy, None if idx is None else sel, self.n)
        return out

    def map_poses(self, robot_xy, robot_theta, ball_xy) -> np.ndarray:
        return self.base.map_poses(robot_xy, robot_theta, ball_xy)
