# lemsoccer: the training dashboard (FastAPI on 8000, viser 3-D scene on 8080), exposed
# (bound to 0.0.0.0), so its controls need a token, from the environment:
#   docker build -t lemsoccer .
#   export LEMSOCCER_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(16))')
#   docker run --rm -e LEMSOCCER_TOKEN -p 8000:8000 -p 8080:8080 -v lemsoccer-runs:/app/runs lemsoccer
# then open http://localhost:8000/?token=$LEMSOCCER_TOKEN to steer, http://localhost:8000/ to watch
# (the page embeds the scene from port 8080 of the same host, so publish both ports under the
# same numbers). Without LEMSOCCER_TOKEN the container stops at once and says how to set it.
# The run is checkpointed into /app/runs/serve every minute and on docker stop; with the
# volume, the next container continues it (docker run ... lemsoccer --fresh: a new run).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependencies first (from pyproject.toml alone), so a source change does not reinstall them.
COPY pyproject.toml ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt
# uvicorn's C HTTP parser and event loop, which it takes when installed: the server shares the
# trainer's GIL, and with them a room of 50 pages costs the training less (benchmarks/bench_viewers.py)
RUN pip install "httptools>=0.6,<1" "uvloop>=0.19,<1"

# Then the source; an editable install keeps static/ next to app/, where the server looks.
COPY README.md ./
COPY core ./core
COPY app ./app
COPY static ./static
RUN pip install --no-deps -e .

EXPOSE 8000 8080

HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/status', timeout=4)"

# The shell only checks for the token, then exec's the server (so Ctrl-C / docker stop,
# SIGINT/SIGTERM, reach it and it stops all three parts and writes its last checkpoint).
# Arguments after the image name go to serve: docker run ... lemsoccer --fresh --viser-controls
ENTRYPOINT ["sh", "-c", "if [ -z \"${LEMSOCCER_TOKEN:-}\" ]; then echo 'lemsoccer: this container serves the dashboard to other machines, so its controls need a token. Set one: docker run -e LEMSOCCER_TOKEN=<secret, 8+ characters> ... (e.g. export LEMSOCCER_TOKEN=$(python3 -c \"import secrets; print(secrets.token_urlsafe(16))\") first, then docker run -e LEMSOCCER_TOKEN ...)' >&2; exit 2; fi; exec lemsoccer serve --host 0.0.0.0 \"$@\"", "lemsoccer-serve"]
CMD []
