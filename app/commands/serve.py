"""`lemsoccer serve`: the background trainer, the viser scene and the dashboard/API.

A run waits at its step (0 for a fresh one) until start is pressed, and says so;
``--autostart`` starts training as soon as the servers are up. The dashboard's URL is
printed first and last (viser prints its own boxed address in between). Ports are bound
before anything starts, so a port in use is a clear error (exit 2),
never a silent move to the next one. The trainer is checkpointed into ``--run-dir``
(default runs/serve) every ``--checkpoint-every-s`` seconds and on the way out, and a
serve started on a run folder with checkpoints continues from the newest whole one
(``--fresh``: a new run; the old checkpoints are put aside, not deleted). Ctrl-C (or SIGTERM) stops uvicorn, which runs
the app's lifespan shutdown: the viser server and the worker thread stop with it.
"""
from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    from core.learning.lem import CURRICULA

    from ..settings import MODES

    p = sub.add_parser("serve", help="train in the background and serve the dashboard (3-D scene, API)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="dashboard and API port (0: any free port)")
    p.add_argument("--viser-port", type=int, default=8080, help="viser 3-D scene port (0: any free port)")
    p.add_argument("--mode", choices=list(MODES), default=None,
                   help="fast (default): all fields at full speed; watch: one field in real time (30 Hz)")
    p.add_argument("--fields", type=int, default=None, help="fields side by side in fast mode (default: as lemsoccer train)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--curriculum", choices=list(CURRICULA), default=None)
    p.add_argument("--paused", action="store_true",
                   help="wait for start (the default now: a run waits at its step until start is pressed)")
    p.add_argument("--autostart", action="store_true",
                   help="start training as soon as the servers are up (a resumed run continues at once)")
    p.add_argument("--run-dir", default=None,
                   help="folder of the run's checkpoints (default runs/serve, or LEMSOCCER_RUN_DIR); a serve started"
                        " on a folder with checkpoints continues from the newest whole one")
    p.add_argument("--checkpoint-every-s", type=float, default=None,
                   help="seconds between checkpoints while training (default 60; 0: none); one more on the way out")
    p.add_argument("--fresh", action="store_true",
                   help="start a new run even if the run folder has checkpoints (they are put aside, not deleted)")
    p.add_argument("--token", default=None,
                   help="required by every control, settings and upload request (Authorization: Bearer TOKEN or"
                        " X-Token); needed to bind anything but 127.0.0.1. Prefer the environment variable"
                        " LEMSOCCER_TOKEN: a flag shows in the process list")
    p.add_argument("--viser-controls", action=argparse.BooleanOptionalAction, default=None,
                   help="show the controls in the viser panel (default: on 127.0.0.1 yes; exposed no, as the"
                        " viser port has no token: anyone who reaches it could steer)")
    p.add_argument("--lessons", default=None, metavar="DIR",
                   help="offer the lesson files of DIR instead of the built-in ones (or LEMSOCCER_LESSONS_DIR;"
                        " check them first with lemsoccer lessons --check)")
    p.add_argument("--insecure-no-token", action="store_true",
                   help="bind another address without a token: anyone who reaches the port can steer (not for a class)")
    p.set_defaults(func=run)


DEFAULT_RUN_DIR = "runs/serve"
EXPERIMENT_FLAGS = ("seed", "curriculum")  # a change would start another experiment
LAYOUT_FLAGS = ("mode", "fields")  # applied to a resumed run, which keeps what it learned


class RunConflict(ValueError):
    pass


def open_run(run_dir: str, flags: dict, fresh: bool, params):
    """The session to continue (None: a new run from the flags). Reports what it did."""
    from ..checkpoints import resume, start_fresh
    from ..session import Session

    if fresh:
        aside = start_fresh(run_dir)
        if aside:
            print(f"lemsoccer serve: --fresh: the earlier run's checkpoints are now in {aside}", flush=True)
        return None
    try:
        found = resume(run_dir, params)
    except ValueError as exc:
        print(f"lemsoccer serve: warning: {exc}; starting a new run (the files are kept as *.refused)",
              file=sys.stderr, flush=True)
        return None
    if found is None:
        return None
    for path, why in found.refused:
        print(f"lemsoccer serve: skipped {path}: {why}", file=sys.stderr, flush=True)
    for note in found.notes:
        print(f"lemsoccer serve: note: {note}", file=sys.stderr, flush=True)
    saved = found.settings
    differ = [k for k in EXPERIMENT_FLAGS if k in flags and flags[k] != getattr(saved, k)]
    if differ:
        raise RunConflict(
            f"{run_dir} holds a run with " + ", ".join(f"{k} {getattr(saved, k)}" for k in differ)
            + "; " + ", ".join(f"--{k} {flags[k]}" for k in differ) + " would start another experiment. "
            "Add --fresh to start anew (the old checkpoints are put aside), or leave the flag out to continue it")
    session = Session(saved, params, trainer=found.trainer, uploaded_q=found.uploaded_q)
    layout = {k: flags[k] for k in LAYOUT_FLAGS if k in flags and flags[k] != getattr(saved, k)}
    if layout:
        session.apply(saved.merged(layout))
    t = session.trainer
    print(f"lemsoccer serve: resuming from {found.path} at step {t.primitives:,} (stage {t.curriculum.stage}/"
          f"{max(t.curriculum.m, 1)}, {t.updates:,} updates, {session.settings.mode} mode); --fresh starts a new run",
          flush=True)
    return session


def display_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host


def run(args) -> int:
    import uvicorn
    from pydantic import ValidationError

    from core.params import Params

    from ..api import create_app
    from ..api.security import TOKEN_HINT
    from ..ports import PortInUse, bind_socket, ensure_free
    from ..services import Services
    from ..settings import ServeSettings, TrainSettings

    flags = {k: v for k, v in {"mode": args.mode, "fields": args.fields, "seed": args.seed,
                               "curriculum": args.curriculum}.items() if v is not None}
    try:
        settings = ServeSettings.from_env(host=args.host, port=args.port, viser_port=args.viser_port,
                                          autostart=True if args.autostart and not args.paused else None,
                                          token=args.token or None,
                                          viser_controls=args.viser_controls, run_dir=args.run_dir,
                                          checkpoint_interval_s=args.checkpoint_every_s, lessons_dir=args.lessons)
        if settings.run_dir is None:
            settings = settings.model_copy(update={"run_dir": DEFAULT_RUN_DIR})
        train = TrainSettings(**flags)
    except ValidationError as exc:
        raise ValueError(str(exc)) from None
    from ..lessons import load_lessons

    load_lessons(settings.lessons_dir)  # a missing folder or a broken lesson: one line, exit 2, before any port
    if settings.exposed and settings.token is None and not args.insecure_no_token:
        print(f"lemsoccer serve: error: --host {settings.host} lets other machines reach the dashboard, so its "
              f"controls need a token: {TOKEN_HINT}; or keep the default --host 127.0.0.1", file=sys.stderr)
        return 2
    if settings.exposed and settings.token is None:
        print(f"lemsoccer serve: warning: exposed on {settings.host} without a token: anyone who reaches "
              "the port can steer the training", file=sys.stderr)
    try:
        api_socket = bind_socket(settings.host, settings.port, "port")
        ensure_free(settings.host, settings.viser_port, "viser port")
    except PortInUse as exc:
        print(f"lemsoccer serve: error: {exc}", file=sys.stderr)
        return 2
    params = Params()
    try:
        session = open_run(settings.run_dir, flags, args.fresh, params)
    except RunConflict as exc:
        api_socket.close()
        print(f"lemsoccer serve: error: {exc}", file=sys.stderr)
        return 2
    if args.paused and settings.autostart:
        settings = settings.model_copy(update={"autostart": False})
    services = Services(settings, train, params, session=session)
    services.api_port = api_socket.getsockname()[1]
    host = display_host(settings.host)
    dashboard = f"http://{host}:{services.api_port}/"
    print(f"lemsoccer serve: dashboard {dashboard}  (starting; the viser scene prints its own address below)",
          flush=True)

    def announce(s: Services) -> None:
        t = s.worker.session.trainer
        if settings.autostart:
            where = "training at once (--autostart)" + (f" from step {t.primitives:,}" if t.primitives else "")
        elif t.primitives:
            where = (f"waiting: resumes at step {t.primitives:,} (stage {t.curriculum.stage}/{max(t.curriculum.m, 1)})"
                     " when start is pressed")
        else:
            where = "waiting at step 0: press start on the dashboard (--autostart starts at once)"
        print(f"lemsoccer serve: viser scene http://{host}:{s.viser_port}/ (embedded in the dashboard), "
              f"API docs {dashboard}docs; {s.worker.session.settings.mode} mode, {where}. Ctrl-C stops.", flush=True)
        every = settings.checkpoint_interval_s
        print(f"lemsoccer serve: run folder {settings.run_dir}: "
              + (f"a checkpoint every {every:g} s and on the way out" if every else "no checkpoints (0 s)"), flush=True)
        if settings.token is not None:
            print("lemsoccer serve: controls, settings and uploads need the token: open the page as "
                  f"http://{host}:{s.api_port}/?token=<token> (or type it when asked); viser panel "
                  f"{'with' if settings.show_viser_controls else 'without'} controls", flush=True)
        print(f"lemsoccer serve: dashboard {dashboard}  <- open this", flush=True)

    services.on_start.append(announce)
    # keep-alive 20 s (uvicorn: 5): a page polls every few seconds, and a connection closed just as a
    # client reuses it fails that request
    config = uvicorn.Config(create_app(services), log_level="warning", lifespan="on", timeout_graceful_shutdown=2,
                            timeout_keep_alive=20)
    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame) -> None:
            services.stopping.set()  # the event streams end now instead of holding the shutdown up
            services.bell.ring()
            super().handle_exit(sig, frame)

    server = Server(config)
    try:
        server.run(sockets=[api_socket])
    except KeyboardInterrupt:
        pass  # uvicorn shut down gracefully, then re-raised the Ctrl-C it had caught
    finally:
        api_socket.close()
    if not server.started:
        print("lemsoccer serve: error: the servers did not start (see above)", file=sys.stderr)
        return 2
    print("lemsoccer serve: stopped", flush=True)
    return 0
