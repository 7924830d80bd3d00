"""`lemsoccer serve`: the background trainer, the viser scene and the dashboard/API.

Ports are bound before anything starts, so a port in use is a clear error (exit 2),
never a silent move to the next one. Ctrl-C (or SIGTERM) stops uvicorn, which runs
the app's lifespan shutdown: the viser server and the worker thread stop with it.
"""
from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser("serve", help="train in the background and serve the dashboard (3-D scene, API)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="dashboard and API port (0: any free port)")
    p.add_argument("--viser-port", type=int, default=8080, help="viser 3-D scene port (0: any free port)")
    p.add_argument("--mode", choices=["fast", "watch"], default="fast",
                   help="fast: all fields at full speed; watch: one field in real time (30 Hz)")
    p.add_argument("--fields", type=int, default=None, help="fields side by side in fast mode (default: as lemsoccer train)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--curriculum", choices=["lem-goal-size", "lem-ball-position", "none"], default=None)
    p.add_argument("--paused", action="store_true", help="do not start training until asked")
    p.add_argument("--token", default=None,
                   help="required by every control, settings and upload request (Authorization: Bearer TOKEN or"
                        " X-Token); needed to bind anything but 127.0.0.1. Prefer the environment variable"
                        " LEMSOCCER_TOKEN: a flag shows in the process list")
    p.add_argument("--viser-controls", action=argparse.BooleanOptionalAction, default=None,
                   help="show the controls in the viser panel (default: on 127.0.0.1 yes; exposed no, as the"
                        " viser port has no token: anyone who reaches it could steer)")
    p.add_argument("--insecure-no-token", action="store_true",
                   help="bind another address without a token: anyone who reaches the port can steer (not for a class)")
    p.set_defaults(func=run)


def display_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host


def run(args) -> int:
    import uvicorn
    from pydantic import ValidationError

    from ..api import create_app
    from ..api.security import TOKEN_HINT
    from ..ports import PortInUse, bind_socket, ensure_free
    from ..services import Services
    from ..settings import ServeSettings, TrainSettings

    try:
        settings = ServeSettings.from_env(host=args.host, port=args.port, viser_port=args.viser_port,
                                          autostart=not args.paused, token=args.token or None,
                                          viser_controls=args.viser_controls)
        train = TrainSettings(**{k: v for k, v in {"mode": args.mode, "fields": args.fields, "seed": args.seed,
                                                   "curriculum": args.curriculum}.items() if v is not None})
    except ValidationError as exc:
        raise ValueError(str(exc)) from None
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
    services = Services(settings, train)
    services.api_port = api_socket.getsockname()[1]

    def announce(s: Services) -> None:
        host = display_host(settings.host)
        print(f"lemsoccer serve: dashboard http://{host}:{s.api_port}/  (API docs /docs, "
              f"viser scene http://{host}:{s.viser_port}/); training {train.mode} mode, "
              f"{'paused' if args.paused else 'running'}. Ctrl-C stops.", flush=True)
        if settings.token is not None:
            print("lemsoccer serve: controls, settings and uploads need the token: open the page as "
                  f"http://{host}:{s.api_port}/?token=<token> (or type it when asked); viser panel "
                  f"{'with' if settings.show_viser_controls else 'without'} controls", flush=True)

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
