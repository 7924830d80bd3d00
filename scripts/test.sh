#!/usr/bin/env bash
# Set up (a venv in .venv) and run the whole test suite.
# The browser test uses Debian's chromium at /usr/bin/chromium (apt-get install -y chromium);
# without it that one test is skipped with its reason.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
exec .venv/bin/python -m pytest -q -rs "$@"
