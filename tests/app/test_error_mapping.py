"""Which errors are the client's: only the study's own validation (InvalidInput) is a 422;
any other ValueError inside a request is a bug, answered 500 and logged."""

from __future__ import annotations

import logging

from app.study.protocol import InvalidInput


def test_the_studys_own_validation_is_a_422_naming_the_field(server):
    r = server.put("/api/study", {"scenario": "moon"})
    assert r.status_code == 422 and r.json()["detail"].startswith("scenario: ")


def test_an_internal_value_error_is_a_500_with_a_log_line_not_a_client_error(server, monkeypatch, caplog):
    def broken():
        raise ValueError("math domain error")  # e.g. a bug deep in a computation

    monkeypatch.setattr(server.lab, "status", broken)
    with caplog.at_level(logging.ERROR, logger="pedsafe.server"):
        r = server.get("/api/status")
    assert r.status_code == 500 and r.json() == {"detail": "internal error"}
    logged = [rec for rec in caplog.records if rec.name == "pedsafe.server" and rec.levelno == logging.ERROR]
    assert logged and "GET /api/status" in logged[0].getMessage()
    assert logged[0].exc_info is not None and "math domain error" in str(logged[0].exc_info[1])


def test_an_invalid_input_raised_inside_a_request_is_a_422(server, monkeypatch):
    def refuse(changes):
        raise InvalidInput("timeout_s: refused by the study")

    monkeypatch.setattr(server.lab.store, "update_study", refuse)
    r = server.put("/api/study", {"timeout_s": 30.0})
    assert r.status_code == 422 and r.json() == {"detail": "timeout_s: refused by the study"}
