# lemsoccer: the training dashboard (FastAPI on 8000, viser 3-D scene on 8080).
#   docker build -t lemsoccer .
#   docker run --rm -p 8000:8000 -p 8080:8080 lemsoccer
# then open http://localhost:8000/ (the page embeds the scene from port 8080 of the same host,
# so publish both ports under the same numbers).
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

# Then the source; an editable install keeps static/ next to app/, where the server looks.
COPY README.md ./
COPY core ./core
COPY app ./app
COPY static ./static
RUN pip install --no-deps -e .

EXPOSE 8000 8080

HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/status', timeout=4)"

# exec form: Ctrl-C / docker stop (SIGINT/SIGTERM) reach the server, which stops all three parts.
CMD ["lemsoccer", "serve", "--host", "0.0.0.0"]
