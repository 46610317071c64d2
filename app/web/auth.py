"""Who may do what: the experimenter password, bearer tokens, participant survey tokens.

* The experimenter logs in with the password (``POST /api/login``) and gets a
  bearer token (random, 12 h; only its SHA-256 is stored, in the study database,
  so a restart keeps the console logged in).
* The password is ``PEDSAFE_PASSWORD`` or, on a loopback host only, generated at
  first start, printed, and kept in ``<data>/password`` (mode 0600). Serving on a
  non-loopback address without ``PEDSAFE_PASSWORD`` is refused: a password that
  only the server's terminal has seen must not guard a network.
* A participant's survey token (made at registration) can read that participant's
  survey status and submit ratings for that participant's trials, nothing else.
* ``POST /api/estop`` needs no token at all: stopping the robot must never fail
  on an expired login.
* Wrong passwords are answered after a delay that doubles per recent failure of that
  client (0.25 s up to 4 s, awaited on the event loop, holding no thread); 10 within
  5 minutes lock the client out for 5 minutes (HTTP 429 with ``Retry-After``).
  The lockout is per client address and touches nothing but the login.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
import secrets
from collections.abc import Mapping
from pathlib import Path

from fastapi import HTTPException, Request, Security
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.store.rows import ParticipantRow
from app.web.throttle import LoginGuard, LoginPolicy

TOKEN_TTL_S = 12 * 3600.0
PASSWORD_FILE = "password"


class AuthConfigError(Exception):
    """The server must not start with this configuration (CLI exit 2)."""


def is_loopback(host: str) -> bool:
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def resolve_password(data_dir: str | os.PathLike, host: str,
                     env: Mapping[str, str] | None = None) -> tuple[str, bool]:
    """The experimenter password and whether it was generated just now."""
    pw = (os.environ if env is None else env).get("PEDSAFE_PASSWORD")
    if pw:
        if len(pw) < 8:
            raise AuthConfigError("PEDSAFE_PASSWORD: must be at least 8 characters")
        return pw, False
    if not is_loopback(host):
        raise AuthConfigError(f"refusing to serve on {host} without a password: "
                              "set PEDSAFE_PASSWORD (or serve on 127.0.0.1)")
    path = Path(data_dir) / PASSWORD_FILE
    if path.exists():
        return path.read_text().strip(), False
    path.parent.mkdir(parents=True, exist_ok=True)
    pw = secrets.token_urlsafe(12)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(pw + "\n")
    return pw, True


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class Auth:
    """Password check and token issue/verify against the store; ``guard`` paces the guesses."""

    def __init__(self, password: str, store, policy: LoginPolicy | None = None) -> None:
        self._pw_hash = hashlib.sha256(password.encode()).digest()
        self.store = store
        self.guard = LoginGuard(policy)

    def check(self, password: str) -> bool:
        """The password is right (constant-time compare; no delay here: the caller awaits it)."""
        return hmac.compare_digest(hashlib.sha256(password.encode()).digest(), self._pw_hash)

    def issue(self) -> str:
        """A new experimenter token, stored (hashed)."""
        token = secrets.token_urlsafe(32)
        self.store.add_token(token_hash(token), TOKEN_TTL_S)
        return token

    def logout(self, token: str) -> None:
        self.store.drop_token(token_hash(token))

    def who(self, token: str | None) -> tuple[str, ParticipantRow | None] | None:
        """("experimenter", None), ("participant", their record) or None."""
        if not token:
            return None
        if self.store.token_valid(token_hash(token)):
            return "experimenter", None
        p = self.store.participant_by_token(token)
        if p is not None:
            return "participant", p
        return None


def bearer(request: Request) -> str | None:
    h = request.headers.get("authorization", "")
    if h[:7].lower() == "bearer ":
        return h[7:].strip() or None
    return None


# Declares the bearer scheme in the OpenAPI document (so /docs can send a token and schemathesis
# checks that each route refuses a missing or wrong one); the check itself is ``who`` below.
EXPERIMENTER_TOKEN = HTTPBearer(auto_error=False, scheme_name="experimenter",
                                description="the token from POST /api/login")
SURVEY_TOKEN = HTTPBearer(auto_error=False, scheme_name="survey",
                          description="the participant's survey token (or ?token=)")


def require_experimenter(request: Request,
                         _: HTTPAuthorizationCredentials | None = Security(EXPERIMENTER_TOKEN)) -> None:
    """FastAPI dependency: a valid experimenter bearer token (401 / 403 otherwise)."""
    who = request.app.state.auth.who(bearer(request))
    if who is None:
        raise HTTPException(401, "login required (Authorization: Bearer <token> from POST /api/login)",
                            headers={"WWW-Authenticate": "Bearer"})
    if who[0] != "experimenter":
        raise HTTPException(403, "a survey token cannot use this endpoint")


def require_participant(request: Request,
                        _: HTTPAuthorizationCredentials | None = Security(SURVEY_TOKEN)) -> ParticipantRow:
    """FastAPI dependency: the participant whose survey token came as bearer or ``?token=``."""
    token = bearer(request) or request.query_params.get("token")
    who = request.app.state.auth.who(token)
    if who is None or who[1] is None:
        raise HTTPException(401, "a valid survey token is required")
    return who[1]
