"""Bounded work, validated parameters and the server's own guards (issue 20, items 6-8).

Each test sends what broke the server before: a figure request repeating one key thousands of
times, ``Infinity`` and ``1e400`` for positive parameters, a partial parameter update, a foreign
Host header (DNS rebinding), and checks the answer and what was stored.
"""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

from tests.app.apptest_support import serve


@pytest.fixture(scope="module")
def s(tmp_path_factory):
    with serve(tmp_path_factory.mktemp("limits")) as srv:
        yield srv


def test_a_figure_request_repeating_a_key_draws_it_once(s):
    one = s.get("/api/results/figure.svg", params={"keys": "T_p"})
    assert one.status_code == 200
    repeated = s.get("/api/results/figure.svg", params={"keys": ",".join(["T_p"] * 240)})
    assert repeated.status_code == 200 and repeated.content == one.content
    assert repeated.headers["content-disposition"] == 'inline; filename="pedsafe-selection.svg"'


def test_a_figure_request_with_thousands_of_keys_is_a_422_naming_keys(s):
    r = s.get("/api/results/figure.png", params={"keys": ",".join(["D_min"] * 5000)})
    assert r.status_code == 422 and ["query", "keys"] in [e["loc"] for e in r.json()["detail"]]


@pytest.mark.parametrize("raw", ["Infinity", "1e400", "-Infinity"])
@pytest.mark.parametrize("name", ["v_limit", "mass"])
def test_an_infinite_parameter_is_a_422_and_nothing_is_stored(s, raw, name):
    before = s.get("/api/study").json()["params"]["SFM"][name]
    r = s.c.put("/api/study", content=f'{{"params": {{"SFM": {{"{name}": {raw}}}}}}}',
                headers={**s.h, "Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith(f"params.SFM.{name}: must be ")
    assert s.get("/api/study").json()["params"]["SFM"][name] == before


def test_a_partial_parameter_update_keeps_the_variants_other_parameters(s):
    assert s.put("/api/study", {"params": {"PSFM": {"beta": 2.5, "t_h": 1.5}}}).status_code == 200
    r = s.put("/api/study", {"params": {"PSFM": {"alpha": 200.0}}})
    assert r.status_code == 200, r.text
    psfm = r.json()["params"]["PSFM"]
    assert (psfm["alpha"], psfm["beta"], psfm["t_h"]) == (200.0, 2.5, 1.5)
    assert r.json()["params"]["SFM"]["alpha"] == 183.5  # other variants untouched


@pytest.mark.parametrize("path", ["/console.html", "/api/health", "/api/study"])
def test_pages_and_answers_carry_csp_no_framing_and_nosniff(s, path):
    r = s.get(path)
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["referrer-policy"] == "no-referrer"
    csp = r.headers["content-security-policy"]
    assert "script-src 'self';" in csp and "frame-ancestors 'none'" in csp and "object-src 'none'" in csp


def test_the_api_docs_keep_nosniff_without_the_csp_that_would_blank_them(s):
    r = s.get("/docs")
    assert r.status_code == 200 and r.headers["x-content-type-options"] == "nosniff"
    assert "content-security-policy" not in r.headers


@pytest.mark.parametrize("host", ["evil.example", "evil.example:8000", "127.0.0.1.evil.example"])
def test_a_foreign_host_header_is_refused_over_http_and_websocket(s, host):
    r = s.c.get("/api/health", headers={"host": host})
    assert r.status_code == 400 and "is not this server" in r.text
    assert s.c.post("/api/login", json={"password": "x"}, headers={"host": host}).status_code == 400
    with pytest.raises(WebSocketDisconnect), \
            s.c.websocket_connect(f"/ws/telemetry?token={s.token}", headers={"host": host}) as ws:
        ws.receive_text()


@pytest.mark.parametrize("host", ["127.0.0.1:8000", "localhost", "[::1]:8000", "192.168.1.20:8000",
                                  "LOCALHOST:8000"])
def test_loopback_names_and_ip_addresses_are_answered(s, host):
    assert s.c.get("/api/health", headers={"host": host}).status_code == 200


@pytest.mark.parametrize("path,body,field", [
    ("/api/study", {"blinded": 0.0}, "blinded"),  # found by schemathesis: was stored as false
    ("/api/study", {"repeats": "3"}, "repeats"),
    ("/api/participants", {"code": "P77", "age": "30", "gender": "female", "experience": "none",
                           "trust": 4, "consent": True}, "age"),
    ("/api/participants", {"code": "P78", "age": 30, "gender": "female", "experience": "none",
                           "trust": 4, "consent": 1}, "consent"),
])
def test_numbers_and_booleans_are_not_coerced_from_other_types(s, path, body, field):
    before = s.get("/api/study").json()
    r = getattr(s, "put" if path == "/api/study" else "post")(path, body)
    assert r.status_code == 422 and ["body", field] in [e["loc"] for e in r.json()["detail"]], r.text
    assert s.get("/api/study").json() == before
