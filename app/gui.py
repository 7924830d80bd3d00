"""The viser GUI panel. The dashboard page embeds the scene and has its own controls, so
the panel is kept small and out of the field's way: it floats minimised in the top-left
corner (a click opens it), and at its top holds only what belongs to the 3-D scene:

* a one-line status (run state, LEM stage), and **Scene**: show the LEM start sets on
  the field, show the trail, view from behind the goal line or from above.

Below that, closed, **More (for the scene opened alone)**: the tabs a viser tab alone
needs, the same views as the page's:

* **Robot**: the camera view (detected ball and goal outlined, mapped state written on
  it), the current state label, Q(s, .) as bars with the action in flight marked;
* **Q-table**: max_a Q as 11 ball x 29 goal sub-states, the current LEM set outlined;
  a selector shows one action's Q instead;
* **Controls**: start/pause/resume/step/reset, the settings form, Q-table download
  and upload (view only, download alone, when the server is exposed: viser has no token);

and **Curriculum (LEM)**: the stage, Delta Q against epsilon (Eqns 5, 8), the learning
curve (sum of max Q over S_1 + S_2 + S_3, paper Fig 8) with the stage as a step line (it
jumps at the shifts), and the success rate over recent attempts.

GUI callbacks only queue commands to the worker; a refusal comes back as a
notification to the client who asked. Nothing here reads the trainer directly.
"""
from __future__ import annotations

import bisect
import math

import numpy as np
import viser

from core.files.qtable import qtable_npz_bytes
from core.learning.lem import CURRICULA
from core.perception.factory import MAPPERS, NOISES
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS

from . import views
from .session import STEP_UNITS
from .settings import MODES, POLICIES
from .uploads import parse_qtable
from .worker import Refused

HEATMAP_CHOICES = ("max", *ACTION_LABELS)
CURVE_POINTS = 600  # at most this many points per chart (the shift records always kept)


def curve_rows(rows: list[dict], limit: int = CURVE_POINTS, shifts=()) -> list[dict]:
    """About ``limit`` evenly spaced records, plus the records of the LEM shifts (found by
    their step: the records are in step order), without touching the others."""
    n = len(rows)
    if n <= limit:
        return rows
    keep = set(np.linspace(0, n - 1, limit).astype(int).tolist())
    for sh in shifts:
        i = bisect.bisect_left(rows, sh["step"], key=lambda r: r["step"])
        if i < n:
            keep.add(i)
    return [rows[i] for i in sorted(keep)]


PANEL_WIDTH = 250


class DashboardGui:
    def __init__(self, server: viser.ViserServer, worker, params, controls: bool = True, scene=None):
        self.server = server
        self.controls = controls
        self.inputs: dict = {}
        self.worker = worker
        self.params = params
        self.heatmap_action: int | None = None
        self._synced_settings: dict | None = None
        self._stages = 3
        self.scene = scene
        gui = server.gui
        gui.configure_theme(control_width="medium", show_share_button=False, dark_mode=True)
        gui.set_panel_label("LEM soccer: scene")
        self.status = gui.add_markdown("starting ...")
        with gui.add_folder("Scene"):
            self.show_sets = gui.add_checkbox("LEM start sets on the field", True,
                                              hint="the current set S_k bright, the others faint (paper 5.2, 6.1)")
            self.show_trail = gui.add_checkbox("trail (last 3 s)", True)
            views_row = gui.add_button_group("view", ("behind goal line", "from above"))
            self.show_sets.on_update(self._on_scene_options)
            self.show_trail.on_update(self._on_scene_options)
            views_row.on_click(lambda e: self._set_view(e.client, e.target.value))
        with gui.add_folder("More (for the scene opened alone)", expand_by_default=False):
            self._add_more(gui, params, controls)
        panel = gui.main_panel  # out of the field's way: a small bar in the top-left corner
        panel.float(x=8, y=8, width=PANEL_WIDTH)
        panel.minimize()

    def _add_more(self, gui, params, controls: bool) -> None:
        tabs = gui.add_tab_group()
        with tabs.add_tab("Robot", viser.Icon.CAMERA):
            self.state_label = gui.add_text("state", initial_value="", disabled=True)
            self.q_bars = gui.add_image(views.q_bars(np.zeros(9), -1), label="Q(s, .)  orange: chosen, white: best")
            self.camera = gui.add_image(views.placeholder_image(params), label="robot camera")
        with tabs.add_tab("Q-table", viser.Icon.GRID_DOTS):
            self.heatmap_choice = gui.add_dropdown("show", HEATMAP_CHOICES, initial_value="max")
            self.heatmap = gui.add_image(views.q_heatmap(np.zeros((S.N_STATES, 9))), label="Q heatmap")
            self.heatmap_choice.on_update(self._on_heatmap_choice)
        with tabs.add_tab("Controls", viser.Icon.ADJUSTMENTS):
            if controls:
                self._add_controls(gui)
            else:
                self._add_view_only(gui)
        # the curriculum below the tabs, always shown: a uPlot chart fed while hidden in an
        # inactive tab fell far behind in the browser once shown
        with gui.add_folder("Curriculum (LEM)"):
            self.stage = gui.add_markdown("")
            empty = (np.zeros(1), np.zeros(1))
            self.curve = gui.add_uplot(
                data=(*empty, np.ones(1)),
                series=({"label": "step (M)"},
                        {"label": "sum max Q (S1+S2+S3)", "stroke": "#1f77b4", "width": 2},
                        {"label": "stage", "stroke": "#d62728", "width": 1, "scale": "stage", "dash": [4, 4]}),
                scales={"x": {"time": False, "auto": True}, "stage": {"auto": False, "range": [0.5, 3.5]}},
                axes=({}, {"label": "sum max Q"}, {"side": 1, "scale": "stage", "label": "stage"}),
                title="learning curve (Fig 8)", aspect=1.4)
            self.dq = gui.add_uplot(
                data=(*empty, np.zeros(1)),
                series=({"label": "step (M)"}, {"label": "Delta Q (Eqn 5)", "stroke": "#ff7f0e", "width": 2},
                        {"label": "epsilon (Eqn 8)", "stroke": "#2ca02c", "width": 2}),
                scales={"x": {"time": False, "auto": True}},
                title="Delta Q vs epsilon", aspect=1.6)

    def _on_scene_options(self, _event) -> None:
        if self.scene is None:
            return
        self.scene.show_sets = bool(self.show_sets.value)
        self.scene.trail.visible = bool(self.show_trail.value)
        snap = self.worker.snapshot
        lr = snap.learner
        self.scene.update_sets(snap.settings["curriculum"], lr["stage"], lr["stages"], lr["converged"])

    def _set_view(self, client, which: str) -> None:
        from .scene import CAMERA_LOOK_AT, CAMERA_POSITION

        if client is None:
            return
        position, look_at = ((0.0, -0.01, 4.6), (0.0, 0.0, 0.0)) if which == "from above" else (CAMERA_POSITION,
                                                                                               CAMERA_LOOK_AT)
        with client.atomic():
            client.camera.position = position
            client.camera.look_at = look_at

    # ------------------------------------------------------------- controls
    def _add_controls(self, gui) -> None:
        row = gui.add_button_group("run", ("start", "pause", "resume", "reset"))
        row.on_click(lambda e: self._send(e, e.target.value))
        self.step_unit = gui.add_dropdown("step unit", STEP_UNITS, initial_value="primitive")
        step = gui.add_button("step", icon=viser.Icon.PLAYER_TRACK_NEXT)
        step.on_click(lambda e: self._send(e, "step", self.step_unit.value))
        replay = gui.add_button("replay this start", hint="watch mode with a fixed policy: same start again")
        replay.on_click(lambda e: self._send(e, "replay"))
        s = self.worker.snapshot.settings
        with gui.add_folder("settings"):
            self.inputs = {
                "mode": gui.add_dropdown("mode", MODES, initial_value=s["mode"]),
                "policy": gui.add_dropdown("policy (watch)", POLICIES, initial_value=s["policy"]),
                "curriculum": gui.add_dropdown("curriculum", CURRICULA,
                                               initial_value=s["curriculum"]),
                "alpha": gui.add_number("alpha", s["alpha"], min=1e-4, max=1.0, step=1e-3),
                "gamma": gui.add_number("gamma", s["gamma"], min=0.01, max=0.99, step=0.01),
                "dt": gui.add_number("dt", s["dt"], min=1, max=10_000_000, step=1),
                "seed": gui.add_number("seed", s["seed"], min=0, max=2**32 - 1, step=1),
                "mapper": gui.add_dropdown("mapper", MAPPERS, initial_value=s["mapper"]),
                "noise": gui.add_dropdown("noise", NOISES, initial_value=s["noise"]),
                "fields": gui.add_number("fields (fast)", s["fields"], min=1, max=4096, step=1),
            }
            apply = gui.add_button("apply settings", icon=viser.Icon.CHECK)
            apply.on_click(self._on_apply)
        with gui.add_folder("Q-table file"):
            download = gui.add_button("download qtable.npz", icon=viser.Icon.DOWNLOAD)
            download.on_click(self._on_download)
            upload = gui.add_upload_button("upload Q-table (.npz/.csv/.json)", icon=viser.Icon.UPLOAD,
                                           mime_type=".npz,.csv,.json")
            upload.on_upload(self._on_upload)

    def _add_view_only(self, gui) -> None:
        """Exposed mode: this panel has no token, so it only watches; the dashboard page
        (with the token) steers."""
        gui.add_markdown("**View only.** The controls are on the dashboard page, which asks for the "
                         "server's token (`lemsoccer serve --viser-controls` shows them here too).")
        download = gui.add_button("download qtable.npz", icon=viser.Icon.DOWNLOAD)
        download.on_click(self._on_download)

    def _send(self, event, command: str, *args) -> None:
        fut = self.worker.submit(command, *args)
        client = event.client

        def done(f) -> None:
            exc = f.exception()
            if exc is not None and client is not None:
                client.add_notification(f"{command} refused", str(exc), auto_close_seconds=5.0, color="red")

        fut.add_done_callback(done)

    def _on_apply(self, event) -> None:
        changes = {}
        for name, h in self.inputs.items():
            v = h.value
            if name in ("dt", "seed", "fields"):
                v = int(round(v))
            changes[name] = v
        self._send(event, "settings", changes)

    def _on_download(self, event) -> None:
        snap = self.worker.snapshot
        data = qtable_npz_bytes(snap.q, meta={"settings": snap.settings, "steps": snap.steps})
        if event.client is not None:
            event.client.send_file_download("qtable.npz", data)

    def _on_upload(self, event) -> None:
        f = event.target.value
        try:
            q = parse_qtable(f.content)
        except ValueError as exc:
            if event.client is not None:
                event.client.add_notification("upload refused", str(exc), auto_close_seconds=6.0, color="red")
            return
        self._send(event, "qtable", q)

    def _on_heatmap_choice(self, _event) -> None:
        v = self.heatmap_choice.value
        self.heatmap_action = None if v == "max" else ACTION_LABELS.index(v)
        self.update_heatmap(self.worker.snapshot)

    # --------------------------------------------------------------- update
    def update_fast(self, snap, camera_view: np.ndarray) -> None:
        """What changes every frame: status, camera, state, Q(s, .)."""
        st = snap.status
        lr = st["learner"]
        succ = st["success_recent"]
        self.status.content = (
            f"**{st['run_state']}** · {st['mode']} · {st['driver']} · tick {st['tick']:,} · "
            f"{st['steps_per_s']:,.0f} steps/s  \n"
            f"LEM stage {lr['stage']}/{max(lr['stages'], 1)} · learner steps {lr['steps']:,} · "
            f"success {'-' if succ is None else f'{100 * succ:.0f}%'} (last {st.get('recent_n', 0):,} attempts)")
        self.camera.image = camera_view
        self.state_label.value = f"{S.LABELS[snap.state]}   action {ACTION_LABELS[snap.action] if snap.action >= 0 else '-'}"
        self.q_bars.image = views.q_bars(snap.q[snap.state], snap.action)
        if snap.settings != self._synced_settings:
            self._synced_settings = snap.settings
            for name, h in self.inputs.items():  # no callbacks on inputs: setting them applies nothing
                if h.value != snap.settings[name]:
                    h.value = snap.settings[name]

    def update_heatmap(self, snap) -> None:
        self.heatmap.image = views.q_heatmap(snap.q, self.heatmap_action, snap.start_mask, snap.state)

    def update_curves(self, snap) -> None:
        lr = snap.learner
        rows = curve_rows(snap.metric_rows(), CURVE_POINTS, lr["shifts"])
        shifts = ", ".join(f"{s['step'] / 1e6:.2f} M" for s in lr["shifts"]) or "none yet"
        succ = snap.success_recent
        self.stage.content = (
            f"stage **{lr['stage']} / {max(lr['stages'], 1)}** ({snap.settings['curriculum']})"
            f"{' · converged' if lr['converged'] else ''}  \n"
            f"Delta Q {_fmt(lr['delta_q'])} vs epsilon {_fmt(lr['epsilon'])}  \n"
            f"shifts at: {shifts}  \n"
            f"success over recent attempts: {'-' if math.isnan(succ) else f'{100 * succ:.1f}%'}")
        if not rows:
            return
        x = np.array([r["step"] for r in rows], float) / 1e6
        self.curve.data = (x, np.array([r["sum_max_q"] for r in rows], float),
                           np.array([r["stage"] for r in rows], float))
        checked = [r for r in rows if r.get("delta_q") is not None and math.isfinite(r["delta_q"])]
        if checked:  # the first check of a stage has no Delta Q yet; uPlot draws nothing given NaN
            self.dq.data = (np.array([r["step"] for r in checked], float) / 1e6,
                            np.array([r["delta_q"] for r in checked], float),
                            np.array([r["epsilon"] for r in checked], float))
        stages = max(lr["stages"], 1)
        if stages != self._stages:
            self._stages = stages
            self.curve.scales = {"x": {"time": False, "auto": True},
                                 "stage": {"auto": False, "range": [0.5, stages + 0.5]}}


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"


__all__ = ["DashboardGui", "Refused"]
