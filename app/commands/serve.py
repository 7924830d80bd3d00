"""`lemsoccer serve`: the background trainer, the viser scene and the dashboard/API.

Ports are bound before anything starts, so a port in use is a clear error (exit 2),
never a silent move to the next one. Ctrl-C (or SIGTERM) stops uvicorn, which runs
the app's lifespan shutdown: the viser server and the worker thread stop with it.
"""
from __future__ import annotations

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
    p.set_defaults(func=run)


def display_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else host


def run(args) -> int:
    import uvicorn
    from pydantic import ValidationError

    from ..api import create_app
    from ..ports import PortInUse, bind_socket, ensure_free
    from ..services import Services
    from ..settings import ServeSettings, TrainSettings

    try:
        settings = ServeSettings.from_env(host=args.host, port=args.port, viser_port=args.viser_port,
                                          autostart=not args.paused)
        train = TrainSettings(**{k: v for k, v in {"mode": args.mode, "fields": args.fields, "seed": args.seed,
                                                   "curriculum": args.curriculum}.items() if v is not None})
    except ValidationError as exc:
        raise ValueError(str(exc)) from None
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

    services.on_start.append(announce)
    config = uvicorn.Config(create_app(services), log_level="warning", lifespan="on", timeout_graceful_shutdown=2)
    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame) -> None:
            services.stopping.set()  # the event streams end now instead of holding the shutdown up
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
