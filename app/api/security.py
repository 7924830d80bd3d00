"""Exposed mode: the token that guards every endpoint that changes something.

Bound to 127.0.0.1 (the default) the dashboard is this machine's alone. Bound to any
other address, ``lemsoccer serve`` needs a token (``--token`` or ``LEMSOCCER_TOKEN``)
and every control, settings and upload endpoint then asks for it, as
``Authorization: Bearer <token>`` or ``X-Token: <token>``; watching (status, stream,
camera, metrics, downloads, the page itself) stays open, so a class can watch what
the teacher steers. A token set on loopback is required all the same.

The routers declare it as ``dependencies=[TOKEN_REQUIRED]`` (app/api/dependencies.py);
tests/test_security.py walks the app's routes, so a new route that changes something but
forgot it fails there.
"""
from __future__ import annotations

import hmac

from fastapi import HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

MIN_TOKEN_LENGTH = 8
TOKEN_HINT = ("set one with --token TOKEN or the environment variable LEMSOCCER_TOKEN, e.g. "
              "export LEMSOCCER_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(16))')")

bearer = HTTPBearer(auto_error=False, description="the server's token (lemsoccer serve --token / LEMSOCCER_TOKEN)")
x_token = APIKeyHeader(name="X-Token", auto_error=False, description="the same token, as a plain header")


def token_of(request: Request) -> str | None:
    return request.app.state.services.settings.token


def check_token(expected: str | None, given: str | None) -> None:
    """Raise 401 unless no token is set or ``given`` is it (compared in constant time)."""
    if expected is None:
        return
    if not given:
        raise HTTPException(status_code=401, headers={"WWW-Authenticate": "Bearer"},
                            detail="this server needs its token for controls, settings and uploads: send "
                                   "'Authorization: Bearer <token>' or 'X-Token: <token>' (the dashboard page: "
                                   "open it with ?token=<token>)")
    if not hmac.compare_digest(given.encode(), expected.encode()):
        raise HTTPException(status_code=401, headers={"WWW-Authenticate": 'Bearer error="invalid_token"'},
                            detail="wrong token")


async def require_token(request: Request, credentials: HTTPAuthorizationCredentials | None = Security(bearer),
                        header: str | None = Security(x_token)) -> None:
    """The dependency of every endpoint that changes something."""
    check_token(token_of(request), credentials.credentials if credentials is not None else header)
