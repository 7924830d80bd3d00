"""N separate fields for the vector environment, each exactly the single environment's field.

A field of a shared ``World(N)`` sits ``tile_spacing`` metres from the origin, where pymunk's
positions round on a coarser grid than at the origin: its trajectory parts from the same
field alone (``World(1)``, the single environment's) at the 1e-15 level, and an idle field in
a shared space is stepped (standing) where a single environment is not stepped at all. The
vector environment promises that sub-env i runs exactly as ``LemSoccer-v0`` seeded with
seed + i, so here every field is a ``World(1)`` of its own, and one loop steps all fields in
flight with three C calls each (set the velocities, step the space, get the poses): the
functions behind ``pymunk.batch`` (``pymunk._chipmunk_cffi``, pymunk 7), with one record
buffer whose cursor runs through the fields. The arithmetic around them (Eqn 9 velocities,
the ball's friction, outcomes, mapping) runs batched over the fields in flight, value for
value as ``World.drive`` and ``ActionRunner.step`` compute it for one field. Fields with no
action in flight are not stepped. A space per field costs more than one shared space (a
``cpSpaceStep`` of two bodies is about the whole per-field cost of ``World(N)``): exactness
is bought with speed (benchmarks/bench_sim.py).
"""
from __future__ import annotations

from itertools import compress

import numpy as np
import pymunk.batch as pb
from pymunk._chipmunk_cffi import ffi, lib

from core.learning.runner import action_cap, action_ends
from core.params import Params
from core.sim.robot import RobotModel
from core.sim.world import NONE, World, ball_after_step, outcome_codes
from core.spaces.actions import LEFT_COMMAND, RIGHT_COMMAND

_SET = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_GET = pb.BodyFields.POSITION | pb.BodyFields.ANGLE | pb.BodyFields.VELOCITY


def _batch_data(fields: pb.BodyFields, buf: pb.Buffer):
    """pymunk's batch record descriptor over ``buf``; its float cursor advances as records are read
    or written, so one buffer serves the spaces of many fields in turn."""
    if not all(hasattr(lib, f) for f in ("cpSpaceEachBody", "cpSpaceStep", "pmSpaceBodySetIteratorFuncBatched",
                                         "pmSpaceBodyGetIteratorFuncBatched")) or not hasattr(buf, "_float_arr"):
        raise RuntimeError("this pymunk lacks the batch internals LemSoccerVectorEnv steps its fields with")
    data = ffi.new("pmBatchedData *")
    data.fields = fields.value
    data.floatArray = buf._float_arr
    data.intArray = buf._int_arr
    return data


class FieldView:
    """Field i of ``SoloFields`` as a one-field world, what a single-field mapper reads: views into
    the batched arrays, so always current."""

    __slots__ = ("ball_xy", "robot_theta", "robot_xy")

    def __init__(self, fields: SoloFields, i: int):
        self.robot_xy = fields.robot_xy[i:i + 1]
        self.robot_theta = fields.robot_theta[i:i + 1]
        self.ball_xy = fields.ball_xy[i:i + 1]

    def heading(self):
        return np.cos(self.robot_theta), np.sin(self.robot_theta)


# Columns of the float table of the fields in flight (``SoloRunner.run``): robot x, y and ball
# x, y side by side (the rows of ``outcome_codes``), ball velocity, v and omega together (the
# still-frame test), and cos/sin of the heading, computed once a primitive (next velocities, mapper).
_RX, _RY, _BX, _BY, _TH, _BVX, _BVY, _V, _W, _COS, _SIN = range(11)
# ... and of its int table: field index, place in the run's idx, start state, primitives of the
# action and of the attempt, primitives apart, and the action's end (filled when it ends)
_FI, _J, _START, _DONE, _ATT, _APART, _NEXT, _TRUE, _OUT, _TRUNC = range(10)


class SoloFields:
    """N fields, each a ``World(1)`` (its own pymunk space, at the origin), stepped together.

    ``robot_xy``, ``robot_theta``, ``ball_xy``, ``ball_v`` are (N, ...) arrays changed in place
    only (``FieldView`` and the mappers read them); ``SoloRunner.run`` works on a compact table
    of the fields in flight and writes them back. ``rngs[i]`` draws field i's eccentric ball turns."""

    def __init__(self, n: int, params: Params, robot: RobotModel):
        self.n, self.params, self.robot = int(n), params, robot
        self.p = params.field
        self.worlds = [World(1, self.p, robot, np.random.default_rng(0)) for _ in range(self.n)]
        self._spaces = [w.space._space for w in self.worlds]
        self.rngs: list[np.random.Generator | None] = [None] * self.n
        self.robot_xy = np.zeros((self.n, 2))
        self.robot_theta = np.zeros(self.n)
        self.ball_xy = np.zeros((self.n, 2))
        self.ball_v = np.zeros((self.n, 2))
        self.speed, self.turn = self.worlds[0].wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)  # Eqn 9, by action
        # primitives stepped in a row with the bounding boxes of ball and robot apart (no contact,
        # so after ``collision_persistence`` of them the space holds no cached contact either)
        self.apart = np.zeros(self.n, dtype=np.int64)
        self._apart_at = np.hypot(self.p.robot_length, self.p.robot_width) / 2.0 + self.p.ball_radius + 1e-3
        self.persistence = self.worlds[0].space.collision_persistence
        # where ball and robot sit in a space's body records (pymunk's iteration order)
        ids = pb.Buffer()
        pb.get_space_bodies(self.worlds[0].space, pb.BodyFields.BODY_ID, ids)
        order = np.frombuffer(ids.int_buf(), dtype=np.uintp).tolist()
        w0 = self.worlds[0]
        self._br, self._rr = order.index(w0.ball_bodies[0].id), order.index(w0.robot_bodies[0].id)
        lay = pb.get_body_layout(_SET)
        if lay.float_stride != 3 or lay[pb.BodyFields.ANGULAR_VELOCITY][0] != 2:
            raise RuntimeError("unexpected pymunk velocity record layout")
        self._set_rec = np.zeros((self.n, 2, 3))  # vx, vy, w of each body, fields in flight first
        self._set_buf = pb.Buffer()
        self._set_buf.set_float_buf(self._set_rec.reshape(-1))
        self._set_data = _batch_data(_SET, self._set_buf)
        self._get_buf = pb.Buffer()
        self._get_data = _batch_data(_GET, self._get_buf)
        lay = pb.get_body_layout(_GET)
        self._stride = lay.float_stride
        self._pos, self._ang, self._vel = (lay[f][0] for f in (pb.BodyFields.POSITION, pb.BodyFields.ANGLE,
                                                               pb.BodyFields.VELOCITY))
        self._set_fn = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        self._get_fn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")

    def place(self, i: int, robot_xy, robot_theta: float, ball_xy) -> None:
        """Field i at a pose, ball at rest: ``World.place_many`` on its own world."""
        w = self.worlds[i]
        w.place_many([0], [robot_xy], [robot_theta], [ball_xy])
        self.robot_xy[i] = w.robot_xy[0]
        self.robot_theta[i] = w.robot_theta[0]
        self.ball_xy[i] = w.ball_xy[0]
        self.ball_v[i] = 0.0
        self.apart[i] = 0  # contacts cached before the move may linger

    def flight(self, idx: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The tables of fields idx beginning ``actions``: floats (columns ``_RX`` ...) and ints
        (``_FI`` ...; their index, place in idx and apart count filled, the runner's columns 0)."""
        k = len(idx)
        fl = np.empty((k, _SIN + 1))
        self.gather(idx, actions, fl)
        it = np.zeros((k, _TRUNC + 1), dtype=np.int64)
        it[:, _FI] = idx
        it[:, _J] = np.arange(k)
        it[:, _APART] = self.apart[idx]
        return fl, it

    def gather(self, idx: np.ndarray, actions: np.ndarray, fl: np.ndarray) -> None:
        """Fields idx into the float table ``fl`` (columns ``_RX`` ...), beginning ``actions``."""
        fl[:, _RX:_BX] = self.robot_xy[idx]
        fl[:, _BX:_TH] = self.ball_xy[idx]
        fl[:, _TH] = self.robot_theta[idx]
        fl[:, _BVX:_V] = self.ball_v[idx]
        fl[:, _V] = self.speed[actions]
        fl[:, _W] = self.turn[actions]
        np.cos(fl[:, _TH], out=fl[:, _COS])
        np.sin(fl[:, _TH], out=fl[:, _SIN])

    def scatter(self, idx: np.ndarray, fl: np.ndarray) -> None:
        """The poses and ball velocities of table ``fl`` back to fields idx."""
        self.robot_xy[idx] = fl[:, _RX:_BX]
        self.ball_xy[idx] = fl[:, _BX:_TH]
        self.robot_theta[idx] = fl[:, _TH]
        self.ball_v[idx] = fl[:, _BVX:_V]

    def resting(self, fl: np.ndarray, apart: np.ndarray) -> np.ndarray:
        """Rows of the table where a primitive would change nothing: robot and ball standing
        (stop-stop, ball at rest), their boxes apart and no contact cached. pymunk's step then only
        advances its time stamps, which matter only against cached contacts, so every further
        primitive of the action is the same still frame. Never with an eccentric ball (it draws
        each step)."""
        if self.robot.eccentric_turn:
            return np.zeros(len(fl), dtype=bool)
        still = np.logical_and.reduce(fl[:, _BVX:_COS] == 0.0, axis=1)
        still &= apart >= self.persistence
        return still

    def step_spaces(self, spaces: list, k: int) -> np.ndarray:
        """The physics of one primitive on ``spaces`` (those of the k fields in flight, in table
        order), with the velocity records ``_set_rec[:k]`` written: three C calls each, the
        functions behind ``pymunk.batch``. Their body records (k, 2, stride): position, angle, velocity."""
        self._set_buf._float_arr.num = 0
        self._get_buf._float_arr.num = 0
        each, step, dt = lib.cpSpaceEachBody, lib.cpSpaceStep, self.p.time_step
        set_fn, set_data, get_fn, get_data = self._set_fn, self._set_data, self._get_fn, self._get_data
        for space in spaces:
            each(space, set_fn, set_data)
            step(space, dt)
            each(space, get_fn, get_data)
        return np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(k, 2, self._stride)

    def drive(self, fl: np.ndarray, it: np.ndarray, spaces: list) -> np.ndarray:
        """One primitive on the fields of the tables (``World.drive`` of each field's world, value for
        value): ``fl`` and the apart counts of ``it`` updated in place; their outcome codes."""
        k, p, br, rr = len(fl), self.p, self._br, self._rr
        rec = self._set_rec[:k]
        np.multiply(fl[:, _V], fl[:, _COS], out=rec[:, rr, 0])
        np.multiply(fl[:, _V], fl[:, _SIN], out=rec[:, rr, 1])
        rec[:, rr, 2] = fl[:, _W]
        rec[:, br, :2] = fl[:, _BVX:_V]
        data = self.step_spaces(spaces, k)
        pos = self._pos
        fl[:, _RX:_BX] = data[:, rr, pos:pos + 2]
        fl[:, _BX:_TH] = data[:, br, pos:pos + 2]
        fl[:, _TH] = data[:, rr, self._ang]
        turn = None
        if self.robot.eccentric_turn:  # each field's generator, one draw per primitive as World(1)
            sd, rngs = self.robot.eccentric_turn, self.rngs
            turn = np.array([rngs[i].normal(0.0, sd, 1)[0] for i in it[:, _FI].tolist()])
        vel = data[:, br, self._vel:self._vel + 2]
        fl[:, _BVX], fl[:, _BVY] = ball_after_step(vel[:, 0], vel[:, 1], p, turn)
        gap = fl[:, _BX:_TH] - fl[:, _RX:_BX]
        apart = np.logical_or.reduce(np.abs(gap, out=gap) > self._apart_at, axis=1)
        count = it[:, _APART]
        count += 1
        count *= apart
        np.cos(fl[:, _TH], out=fl[:, _COS])
        np.sin(fl[:, _TH], out=fl[:, _SIN])
        return outcome_codes(fl[:, _RX:_TH].T, p)


class BatchMapping:
    """One mapper for all fields (the plain geometric mapper: no generator, per-field arithmetic);
    the fields in flight carry their lost-side memory in the run."""

    reads_fields = False  # maps from the run's table, not from the fields' arrays

    def __init__(self, mapper, fields: SoloFields):
        self.mapper, self.fields = mapper, fields

    def start(self, idx) -> np.ndarray:
        return self.mapper.reset_and_map(self.fields, idx)

    def memory_of(self, idx) -> np.ndarray:
        return self.mapper.memory_of(idx)

    def set_memory(self, idx, memory) -> None:
        self.mapper.set_memory(idx, memory)

    def map(self, fl: np.ndarray, it: np.ndarray, memory: np.ndarray) -> np.ndarray:
        return self.mapper.states_with(fl[:, _RX:_BX], fl[:, _TH], fl[:, _BX:_TH], memory,
                                       (fl[:, _COS], fl[:, _SIN]))


class FieldMapping:
    """A one-field mapper per field (noise, delay, camera image), each drawing from its field's
    generator, called as the single environment calls its own, on the fields' arrays."""

    reads_fields = True  # the run writes the poses back every primitive: the mappers read FieldViews

    def __init__(self, make, fields: SoloFields):
        self.make = make
        self.views = [FieldView(fields, i) for i in range(fields.n)]
        self.mappers = [make(None) for _ in range(fields.n)]
        self._zero = np.zeros(1, dtype=np.int64)

    def renew(self, i: int, rng) -> None:
        self.mappers[i] = self.make(rng)

    def start(self, idx) -> np.ndarray:
        out = np.empty(len(idx), dtype=np.int64)
        for j, i in enumerate(np.asarray(idx).tolist()):
            m, view = self.mappers[i], self.views[i]
            if hasattr(m, "reset_and_map"):
                out[j] = m.reset_and_map(view, self._zero)[0]
            else:
                m.reset(view, self._zero)
                out[j] = m.map(view, self._zero)[0]
        return out

    def memory_of(self, idx) -> np.ndarray:  # each mapper keeps its own
        return np.zeros((2, len(idx)), dtype=np.int8)

    def set_memory(self, idx, memory) -> None:
        pass

    def map(self, fl: np.ndarray, it: np.ndarray, memory: np.ndarray) -> np.ndarray:
        mappers, views = self.mappers, self.views
        return np.array([mappers[i].map(views[i])[0] for i in it[:, _FI].tolist()], dtype=np.int64)


class SoloRunner:
    """``ActionRunner``'s state-change action (paper 4.2) over ``SoloFields``: ``run`` begins one
    action on each given field and steps the fields in flight until every action has ended.
    ``truth`` (a batched noise-free geometric mapper, or None when the mapping is that one)
    maps every primitive too, as the single environment's truth does.

    The fields in flight live in two tables (floats: poses, velocities, heading; ints: index,
    counters, the action's end) and the mapper's memory, shrunk as actions end: a few array
    operations a primitive serve all of them (benchmarks/bench_sim.py).

    ``fast_forward``: with the noise-free geometric mapper (a still frame maps to the same state
    and memory), a field that is ``resting`` ends its action at once with the primitives it would
    have stood through (``action_ends``: the action cap or the attempt cap), instead of stepping
    them: the same results (tests/test_vector_env.py), and stop-stop before a resting ball is
    about 2 in 5 primitives of random play. ``skipped`` counts those primitives.
    ``actions`` (``core.learning.runner.ACTION_MODES``): ``"primitive"`` ends every action
    after one primitive (the cap ``action_cap``)."""

    def __init__(self, fields: SoloFields, mapping, params: Params, truth=None, actions: str = "state-change"):
        self.fields, self.mapping, self.truth, self.ap = fields, mapping, truth, params.actions
        self.action_cap = action_cap(actions, params)
        n = fields.n
        self.state = np.zeros(n, dtype=np.int64)
        self.attempt_primitives = np.zeros(n, dtype=np.int64)
        self.fast_forward = truth is None and not fields.robot.eccentric_turn
        self.skipped = 0
        self.iterations = 0  # primitives the fields in flight were stepped together (benchmarks/bench_sim.py)
        self.stepped = 0  # field-primitives stepped in them

    def place(self, idx):
        """New attempts on fields idx (already placed); their (states, true states)."""
        states = self.state[idx] = self.mapping.start(idx)
        self.attempt_primitives[idx] = 0
        true = states if self.truth is None else self.truth.reset_and_map(self.fields, idx)
        return states, true

    def run(self, idx: np.ndarray, actions: np.ndarray):
        """(next_state, true_state, outcome, truncated, primitives) of each field of idx, in idx order."""
        f, mapping, truth = self.fields, self.mapping, self.truth
        attempt_cap, cap = self.ap.max_primitives_per_attempt, self.action_cap
        fl, it = f.flight(idx, actions)
        it[:, _START] = self.state[idx]
        it[:, _ATT] = self.attempt_primitives[idx]
        memory = mapping.memory_of(idx)
        done_fl, done_it, done_mem = np.empty_like(fl), np.empty_like(it), np.empty_like(memory)
        spaces = [f._spaces[i] for i in idx.tolist()]

        def finish(ended):  # rows that ended: to the done tables (by place in idx), out of flight
            nonlocal fl, it, memory, spaces
            j = it[ended, _J]
            done_fl[j], done_it[j], done_mem[:, j] = fl[ended], it[ended], memory[:, ended]
            keep = ~ended
            fl, it, memory = fl[keep], it[keep], memory[:, keep]
            spaces = list(compress(spaces, keep.tolist()))

        while len(fl):
            if self.fast_forward:
                rest = f.resting(fl, it[:, _APART])
                if rest.any():  # the rest of the action is still frames: stand through them at once
                    r = it[rest]
                    left = np.minimum(cap - r[:, _DONE], attempt_cap - r[:, _ATT])
                    self.skipped += int(left.sum())
                    r[:, _NEXT] = r[:, _TRUE] = r[:, _START]
                    r[:, _TRUNC] = r[:, _ATT] + left >= attempt_cap
                    r[:, _DONE] += left
                    r[:, _OUT] = NONE
                    it[rest] = r
                    finish(rest)
                    if not len(fl):
                        break
            self.iterations += 1
            self.stepped += len(fl)
            out = f.drive(fl, it, spaces)
            it[:, _DONE:_APART] += 1
            if mapping.reads_fields or truth is not None:  # per-field mappers and the truth read the fields' arrays
                f.scatter(it[:, _FI], fl)
            new = mapping.map(fl, it, memory)
            true = new if truth is None else truth.map(f, it[:, _FI])
            ended, trunc = action_ends(new, it[:, _START], out, it[:, _DONE], it[:, _ATT], attempt_cap, cap)
            if ended.any():
                it[:, _NEXT], it[:, _TRUE], it[:, _OUT], it[:, _TRUNC] = new, true, out, trunc
                finish(ended)
        f.scatter(idx, done_fl)
        f.apart[idx] = done_it[:, _APART]
        mapping.set_memory(idx, done_mem)
        next_state, prims = done_it[:, _NEXT], done_it[:, _DONE]
        self.state[idx] = next_state
        self.attempt_primitives[idx] += prims
        return (next_state, done_it[:, _TRUE], done_it[:, _OUT].astype(np.int8), done_it[:, _TRUNC].astype(bool),
                prims)
