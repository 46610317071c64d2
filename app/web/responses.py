"""Every status code the API answers with, as OpenAPI ``responses`` the routers attach.

The OpenAPI document is a contract the console, a lab's own scripts and the schemathesis run
of the tests (tests/app/test_openapi_fuzz.py) check answers against, so it lists each code a
route really returns: 400 (a Host that is not this server, a body that is not JSON), 401/403
(no or the wrong token), 404 (unknown id), 409 (the study's protocol says no), 422 (a bad
field, named: pydantic's list or one "field: message" string) and 503 (storage failed, nothing
saved). ``ErrorOut`` is the one body of them all.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field


class ErrorItem(BaseModel):
    loc: list[str | int] = Field(description="where: e.g. [\"body\", \"age\"]")
    msg: str
    type: str


class ErrorOut(BaseModel):
    detail: str | list[ErrorItem] = Field(description="why; a string names the field first (\"field: ...\")")


# FastAPI's type of ``responses=``: status code (or "default") -> OpenAPI response object.
Responses = dict[int | str, dict[str, Any]]


def _error(description: str) -> dict[str, Any]:
    return {"model": ErrorOut, "description": description}


# On every operation (the Host guard and the storage are in front of all of them).
EVERYWHERE: Responses = {
    400: {"description": "the Host header is not this server's (DNS rebinding guard), or the body "
                         "is not JSON", "content": {"text/plain": {}, "application/json": {"schema": {
                             "$ref": "#/components/schemas/ErrorOut"}}}},
    422: _error("a field is invalid; the answer names it"),
    503: _error("storage failed (a full disk, a lost database): nothing was saved; retry later"),
}
EXPERIMENTER: Responses = {401: _error("no or unknown token: log in"),
                403: _error("a participant's survey token cannot use this")}
PARTICIPANT: Responses = {401: _error("no or unknown survey token"),
               403: _error("this survey token belongs to another participant")}
NOT_FOUND: Responses = {404: _error("no such id")}
CONFLICT: Responses = {409: _error("the study's protocol refuses it now; the answer says why")}
BINARY: Responses = {200: {"content": {"application/octet-stream": {}}, "description": "the file"}}
