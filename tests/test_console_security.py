"""Only the console's own page drives the robot (issue 25): the guard on every request (Host, Origin, the
session's token) at the HTTP level, junk websocket frames to every websocket the console exposes followed
by a working Stop, and slider values checked where they enter, with strict JSON in the log and the state.

The console runs with the scripted MCU of tests/test_console.py behind it (fast); the real browser:
tests/test_console_browser.py."""

from __future__ import annotations

import asyncio
import http.client
import json
import threading
import time
from contextlib import contextmanager

import msgpack
import pytest
import tornado.httpclient
import tornado.websocket
from test_console import LinePlan, ScriptedMcu

from brach_drake.console import logic as lg
from brach_drake.console.logic import OperatorConsole, SessionLog, strict_json
from brach_drake.console.web import FIELDS, ConsoleServer, check_field, parse_command
from brach_drake.params import PAPER_ROBOT

P = PAPER_ROBOT
TOKEN = "t0ken-of-this-test-session-0123456789abcdef"


def strict_loads(text: str):
    """RFC 8259 JSON only: a bare NaN, Infinity or -Infinity is an error (as in JSON.parse)."""

    def reject(name):
        raise ValueError(f"bare {name} is not JSON")

    return json.loads(text, parse_constant=reject)


def test_strict_loads_rejects_what_json_dumps_writes_by_default():
    with pytest.raises(ValueError, match="bare NaN"):
        strict_loads(json.dumps({"spacing_m": float("nan")}))
    assert strict_loads(strict_json({"spacing_m": float("nan"), "v": [float("-inf")]})) == {
        "spacing_m": "nan", "v": ["-inf"]}


@contextmanager
def running_console(tmp_path, view: bool):
    """A ConsoleServer on a free port with its loop in a thread; yields (server, log path)."""
    mcu = ScriptedMcu()
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(mcu, log, LinePlan, params=P, spacing_m=0.4, homing_s=0.2)
    server = ConsoleServer(console, P, http_port=0, token=TOKEN, view=view)

    def step():
        mcu.advance(0.01)
        time.sleep(0.003)

    loop = threading.Thread(target=server.run, args=(step,), daemon=True)
    loop.start()
    try:
        yield server, log.path
    finally:
        server.stop_event.set()
        loop.join(10)
        server.close()
        log.close()


def request(server, method, path, body=None, host=None, headers=None):
    """(status, body text) of one request with exactly the Host and headers given."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{server.port}")
        for k, v in (headers or {}).items():
            conn.putheader(k, v)
        data = b"" if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
        if body is not None:
            conn.putheader("Content-Length", str(len(data)))
        conn.endheaders(data if body is not None else None)
        r = conn.getresponse()
        return r.status, r.read().decode()
    finally:
        conn.close()


def own(server, **extra):
    return {"Origin": f"http://127.0.0.1:{server.port}", "X-Console-Token": TOKEN, **extra}


def command(server, cmd, **kw):
    status, text = request(server, "POST", "/command", cmd, headers=own(server), **kw)
    return status, strict_loads(text)


def state(server):
    status, text = request(server, "GET", "/state.json", headers={"X-Console-Token": TOKEN})
    assert status == 200, text
    return strict_loads(text)


def wait_state(server, pred, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        s = state(server)
        if pred(s):
            return s
        time.sleep(0.02)
    raise AssertionError(f"state not reached within {timeout_s} s: {state(server)}")


def lines(path):
    return [strict_loads(x) for x in path.read_text().splitlines()]


def test_host_origin_and_token_are_checked_on_every_request(tmp_path):
    with running_console(tmp_path, view=False) as (server, path):
        port = server.port
        # the page: any local name of this server, never a foreign Host (DNS rebinding) or another port
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"):
            assert request(server, "GET", "/", host=host)[0] == 200, host
        for host in (f"evil.example:{port}", "127.0.0.1", f"127.0.0.1:{port + 1}", "", f"127.0.0.1:{port}x"):
            status, text = request(server, "GET", "/", host=host)
            assert status == 403 and "foreign Host" in text, (host, status, text)
        assert request(server, "GET", "/../../etc/passwd")[0] == 404  # nothing is served from disk
        assert request(server, "GET", "/meshcat/../../session.jsonl")[0] == 404
        # the state and the commands need the token, in the header or the query
        wrong = TOKEN[:-1] + ("0" if TOKEN[-1] != "0" else "1")
        assert request(server, "GET", "/state.json")[0] == 403
        assert request(server, "GET", "/state.json", headers={"X-Console-Token": wrong})[0] == 403
        assert request(server, "GET", f"/state.json?token={wrong}")[0] == 403
        assert request(server, "GET", f"/state.json?token={TOKEN}")[0] == 200
        assert state(server)["mode"] is None
        n_press = sum(e["event"] == "press" for e in lines(path))
        for headers in ({"X-Console-Token": wrong},  # no Origin (not a browser), wrong token
                        {"Origin": "http://evil.example", "X-Console-Token": TOKEN},  # a foreign page
                        {"Origin": "null", "X-Console-Token": TOKEN},
                        {"Origin": f"http://127.0.0.1:{port + 1}", "X-Console-Token": TOKEN},
                        {"Origin": f"https://127.0.0.1:{port}", "X-Console-Token": TOKEN}):
            for button in lg.BUTTONS:
                status, text = request(server, "POST", "/command", {"button": button}, headers=headers)
                assert status == 403 and "forbidden" in text, (headers, button, status, text)
        status, _ = request(server, "OPTIONS", "/command", headers={"Origin": "http://evil.example",
                                                                   "Access-Control-Request-Method": "POST"})
        assert status == 403
        for host in (f"evil.example:{port}",):  # a rebound name carrying the right token is refused too
            assert request(server, "POST", "/command", {"button": lg.CONNECT}, host=host,
                           headers={"X-Console-Token": TOKEN})[0] == 403
        time.sleep(0.1)
        events = lines(path)
        assert sum(e["event"] == "press" for e in events) == n_press == 0  # nothing was pressed
        refused = [e for e in events if e["event"] == "refused"]
        assert len(refused) == 5 + 3 + 5 * len(lg.BUTTONS) + 2  # one line per refused request
        assert {e["button"] for e in refused if e.get("method") == "POST"} == set(lg.BUTTONS)
        assert all(e["reason"].startswith(("foreign Host", "foreign Origin", "missing token", "wrong token"))
                   for e in refused)
        assert all(TOKEN not in json.dumps(e) for e in events)  # the secret never reaches the log
        # the console's own page, with the token: acts
        status, reply = command(server, {"button": lg.CONNECT})
        assert status == 200 and reply["ok"] is True
        wait_state(server, lambda s: s["link"] == "up" and s["mode"] == "IDLE")


def test_the_printed_url_carries_a_fresh_token_per_session(tmp_path):
    mcu, logs = ScriptedMcu(), []
    tokens = set()
    for i in range(2):
        log = SessionLog(tmp_path / f"{i}.jsonl")
        logs.append(log)
        server = ConsoleServer(OperatorConsole(mcu, log, LinePlan, params=P), P, http_port=0, view=False)
        try:
            token = server.guard.token
            assert server.url == f"http://127.0.0.1:{server.port}/?token={token}" and len(token) >= 40
            tokens.add(token)
        finally:
            server.close()
            log.close()
    assert len(tokens) == 2


def junk_frames() -> list:
    """The probes' frames: invalid msgpack, empty, truncated, 1 MB, wrong types, and well-formed Meshcat
    control messages (a button press, a slider value) that must not act either."""
    press = msgpack.packb({"type": "button", "name": lg.CONNECT})
    return [
        b"\xc1", b"", press[:-3], msgpack.packb({"type": "set_transform", "matrix": b"\x00" * 9})[:-1],
        b"\x00" * 1_000_000,
        msgpack.packb({"type": "button", "name": 5}), msgpack.packb({"type": 7}), msgpack.packb([1, 2, 3]),
        msgpack.packb({"type": "slider", "name": "alpha (u_task weight)", "value": "x"}),
        msgpack.packb({"type": "slider", "name": "Spacing (m)", "value": float("nan")}),
        press, msgpack.packb({"type": "button", "name": lg.STOP}), "text frame", "\x00" * 10,
    ]


async def _send_junk(url: str, origin: str) -> list[str]:
    """Each frame on a connection of its own (a frame that closes the socket does not hide the next);
    returns what happened to each."""
    out = []
    for frame in junk_frames():
        req = tornado.httpclient.HTTPRequest(url, headers={"Origin": origin})
        try:
            ws = await asyncio.wait_for(tornado.websocket.websocket_connect(req), 5)
        except Exception as e:  # noqa: BLE001 - a refused or dead socket is an outcome, recorded
            out.append(f"connect: {type(e).__name__}")
            continue
        try:
            await ws.write_message(frame, binary=isinstance(frame, bytes))
            await asyncio.sleep(0.05)
            out.append("sent")
        except Exception as e:  # noqa: BLE001
            out.append(f"send: {type(e).__name__}")
        ws.close()
    return out


async def _send_junk_on_one_socket(url: str, origin: str) -> list[str]:
    """The frames one after the other on one connection, until it breaks (no new connection: once Meshcat
    stopped listening its port may be another process's)."""
    ws = await asyncio.wait_for(tornado.websocket.websocket_connect(
        tornado.httpclient.HTTPRequest(url, headers={"Origin": origin})), 5)
    out = []
    try:
        for frame in junk_frames():
            await ws.write_message(frame, binary=isinstance(frame, bytes))
            await asyncio.sleep(0.05)
            out.append("sent")
    except tornado.websocket.WebSocketClosedError:
        out.append("closed")
    finally:
        ws.close()
    return out


async def _read_some(url: str, origin: str, n: int) -> list:
    ws = await asyncio.wait_for(tornado.websocket.websocket_connect(
        tornado.httpclient.HTTPRequest(url, headers={"Origin": origin})), 10)
    try:
        return [await asyncio.wait_for(ws.read_message(), 10) for _ in range(n)]
    finally:
        ws.close()


def test_junk_frames_to_every_websocket_leave_stop_working(tmp_path):
    with running_console(tmp_path, view=True) as (server, path):
        view = server.view
        end = time.monotonic() + 60
        while view.port is None and time.monotonic() < end:
            time.sleep(0.05)
        assert view.port is not None, view.down
        origin = f"http://127.0.0.1:{server.port}"
        proxy = f"ws://127.0.0.1:{server.port}/meshcat/?token={TOKEN}"
        # the view's socket through the console: Meshcat's scene arrives (msgpack set_object/... commands)
        scene = [msgpack.unpackb(m) for m in asyncio.run(_read_some(proxy, origin, 3))]
        assert all(isinstance(m, dict) and m["type"].startswith(("set_", "delete")) for m in scene), scene
        assert status_of(server, "/meshcat/", origin="http://evil.example") == 403
        assert status_of(server, f"/meshcat/?token={TOKEN}", origin="http://evil.example") == 403
        assert status_of(server, "/meshcat/", origin=origin) == 403  # no token
        assert status_of(server, f"/?token={TOKEN}", origin="http://evil.example") == 403  # the page's path

        through_proxy = asyncio.run(_send_junk(proxy, origin))
        assert through_proxy.count("sent") >= len(junk_frames()) - 1, through_proxy
        time.sleep(0.3)
        assert view.alive(), f"a frame through the console's proxy reached Meshcat: {view.down}"
        # straight to Meshcat's own port on 127.0.0.1 (a local page can guess it): only the view may die
        direct = asyncio.run(_send_junk_on_one_socket(f"ws://127.0.0.1:{view.port}/", "http://evil.example"))
        assert "sent" in direct, direct

        # the console lives, its channel works, and Stop acts
        assert command(server, {"button": lg.CONNECT})[1]["ok"] is True
        wait_state(server, lambda s: s["link"] == "up" and s["mode"] == "IDLE")
        assert command(server, {"button": lg.UPLOAD})[1]["ok"] is True
        assert command(server, {"button": lg.MOVE})[1]["ok"] is True
        wait_state(server, lambda s: s["mode"] == "HOMING" or s["mode"] == "READY")
        t_stop = time.monotonic()
        status, reply = command(server, {"button": lg.STOP})
        assert status == 200 and reply["ok"] is True, reply
        s = wait_state(server, lambda s: s["mode"] == "IDLE" and not s["motors_on"])
        stop_s = time.monotonic() - t_stop
        events = lines(path)
        stops = [e for e in events if e["event"] == "result" and e["button"] == lg.STOP]
        assert stops and stops[-1]["ok"] is True and stop_s < 2.0
        presses = [e["button"] for e in events if e["event"] == "press"]
        assert presses == [lg.CONNECT, lg.UPLOAD, lg.MOVE, lg.STOP]  # no frame pressed anything
        if not view.alive():  # the view died of a direct frame: the console said so, went on, restarts it
            assert "Meshcat process ended" in s["view"]["message"] and s["view"]["up"] is False
            assert "restarts in" in s["view"]["message"]
            assert [e for e in events if e["event"] == "view" and e["state"] == "down"]
            wait_state(server, lambda s: s["view"]["up"] and s["view"]["port"], timeout_s=60)
            assert server.view is not view and [e for e in lines(path) if e.get("state") == "restarted"]
            scene = [msgpack.unpackb(m) for m in asyncio.run(_read_some(proxy, origin, 3))]
            assert all(m["type"].startswith(("set_", "delete")) for m in scene), scene  # the new view
        print(f"direct frames: {direct}; view alive after them: {view.alive()}; Stop in {stop_s:.3f} s")


def status_of(server, path, origin) -> int:
    """The status of a websocket handshake on ``path`` from a page of ``origin`` (101: accepted)."""
    import base64
    import os

    return request(server, "GET", path, headers={
        "Origin": origin, "Upgrade": "websocket", "Connection": "Upgrade",
        "Sec-WebSocket-Key": base64.b64encode(os.urandom(16)).decode(), "Sec-WebSocket-Version": "13"})[0]


def test_slider_values_are_checked_where_they_enter(tmp_path):
    bad = [  # (raw JSON body, the field it names)
        (b'{"field": "spacing_m", "value": NaN}', "spacing_m"),
        (b'{"field": "spacing_m", "value": 1e999}', "spacing_m"),
        (b'{"field": "spacing_m", "value": -Infinity}', "spacing_m"),
        (b'{"field": "spacing_m", "value": "NaN"}', "spacing_m"),
        (b'{"field": "spacing_m", "value": null}', "spacing_m"),
        (b'{"field": "spacing_m", "value": true}', "spacing_m"),
        (b'{"field": "spacing_m", "value": [0.4]}', "spacing_m"),
        (b'{"field": "spacing_m", "value": 0.56}', "spacing_m"),
        (b'{"field": "spacing_m", "value": 0.2}', "spacing_m"),
        (b'{"field": "spacing_m"}', "spacing_m"),
        (b'{"field": "alpha", "value": 5}', "alpha"),
        (b'{"field": "alpha", "value": -1}', "alpha"),
        (b'{"field": "alpha", "value": NaN}', "alpha"),
        (b'{"field": "Spacing (m)", "value": 0.4}', "spacing_m, alpha"),
        (b'{"button": "Go"}', "the buttons are"),
        (b'{"button": 3}', "the buttons are"),
        (b"\xc1\xff", "not JSON"),
        (b"[1, 2]", "a command is"),
    ]
    with running_console(tmp_path, view=False) as (server, path):
        for body, named in bad:
            status, text = request(server, "POST", "/command", body, headers=own(server))
            reply = strict_loads(text)
            assert status == 400 and reply["ok"] is False and named in reply["message"], (body, reply)
            if named in FIELDS:
                lo, hi, _ = FIELDS[named]
                assert f"{lo}..{hi}" in reply["message"], reply
        s = state(server)
        assert s["selected"] == {"spacing_m": 0.4, "alpha": 0.0, "controller": "pid"}  # nothing changed
        # the session goes on: a valid value is taken, and the log and the state stay strict JSON
        assert command(server, {"field": "spacing_m", "value": 0.35})[1]["ok"] is True
        assert command(server, {"field": "alpha", "value": 0.5})[1]["ok"] is True
        want = {"spacing_m": 0.35, "alpha": 0.5, "controller": "pid_iol"}
        assert wait_state(server, lambda s: s["selected"] == want)["selected"] == want
        time.sleep(0.2)
        events = lines(path)  # strict: a bare NaN anywhere fails here
        refused = [e for e in events if e["event"] == "refused"]
        assert len(refused) == len(bad)
        assert refused[0]["reason"] == "spacing_m = nan: the page offers 0.25..0.55"
        selects = [e for e in events if e["event"] == "select"]
        assert [(e.get("spacing_m"), e.get("alpha")) for e in selects] == [(0.35, None), (None, 0.5)]
        assert strict_loads(request(server, "GET", f"/state.json?token={TOKEN}")[1])["log"]


def test_the_checks_name_field_value_and_range():
    assert check_field("alpha", 1) == 1.0 and check_field("spacing_m", 0.25) == 0.25
    for name, value, msg in (("alpha", float("nan"), "alpha = nan: the page offers 0.0..1.0"),
                             ("spacing_m", "0.4", "spacing_m = '0.4': a number 0.25..0.55 is required"),
                             ("spacing_m", False, "spacing_m = False: a number"),
                             ("q1", 0.1, "unknown field 'q1'; the fields are spacing_m, alpha")):
        with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(".", r"\.")):
            check_field(name, value)
    assert parse_command(b'{"button": "Stop"}') == {"button": "Stop"}
    assert parse_command(b'{"field": "alpha", "value": 0.25}') == {"field": "alpha", "value": 0.25}


def test_the_logic_refuses_what_the_page_would_never_send(tmp_path):
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(ScriptedMcu(), log, LinePlan, params=P)
    for kw in ({"spacing_m": float("nan")}, {"spacing_m": -0.4}, {"alpha": float("nan")}, {"alpha": 5},
               {"alpha": "0.5"}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            console.select(**kw)
    assert (console.spacing_m, console.alpha) == (0.4, 0.0)
    log.write("probe", 0.0, value=float("nan"), values=[float("inf")])
    assert lines(log.path)[-1]["value"] == "nan" and lines(log.path)[-1]["values"] == ["inf"]
    log.close()


def test_a_wildcard_bind_still_checks_host_and_requires_the_token():
    import socket

    from brach_drake.console.web import Guard, bind_warning

    guard = Guard("0.0.0.0", 7080, token=TOKEN)
    me = socket.gethostname().lower()
    ok = {"Host": f"{me}:7080", "Origin": f"http://{me}:7080"}
    assert guard.check(ok, None, need_token=True) == "missing token"
    assert guard.check(ok, TOKEN, need_token=True) is None
    assert guard.check({**ok, "X-Console-Token": TOKEN}, None, need_token=True) is None
    assert guard.check({**ok, "Host": "evil.example:7080"}, TOKEN, need_token=True).startswith("foreign Host")
    assert guard.check({**ok, "Origin": "http://evil.example"}, TOKEN, True).startswith("foreign Origin")
    assert "evil.example" not in guard.hosts and "127.0.0.1" in guard.hosts
    warning = bind_warning("0.0.0.0")
    assert "anyone who reaches" in warning and "token" in warning and "SSH tunnel" in warning
    loopback = Guard("127.0.0.1", 7080, token=TOKEN)
    assert loopback.check({"Host": f"{me}:7080"}, TOKEN, True) == f"foreign Host '{me}:7080'" or me in (
        "localhost",)


def test_half_open_connections_do_not_delay_stop(tmp_path):
    """Hundreds of connections that never finish their request (as the probes opened 600) leave the
    console's channel and Stop as fast as before."""
    import socket

    with running_console(tmp_path, view=False) as (server, path):
        assert command(server, {"button": lg.CONNECT})[1]["ok"] is True
        wait_state(server, lambda s: s["link"] == "up" and s["mode"] == "IDLE")
        hanging = []
        try:
            for _ in range(300):
                s = socket.create_connection(("127.0.0.1", server.port), timeout=5)
                s.sendall(b"POST /command HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Length: 99\r\n\r\n{"
                          % server.port)
                hanging.append(s)
            t0 = time.monotonic()
            status, reply = command(server, {"button": lg.STOP})
            took_s = time.monotonic() - t0
        finally:
            for s in hanging:
                s.close()
        assert status == 200 and reply["ok"] is True and took_s < 1.0, (reply, took_s)
        stop = lines(path)
        assert [e["button"] for e in stop if e["event"] == "press"] == [lg.CONNECT, lg.STOP]


def test_a_stop_that_arrives_with_other_commands_acts_last(tmp_path):
    mcu = ScriptedMcu()
    log = SessionLog(tmp_path / "session.jsonl")
    console = OperatorConsole(mcu, log, LinePlan, params=P, homing_s=0.2)
    server = ConsoleServer(console, P, http_port=0, token=TOKEN, view=False)
    try:
        for button in (lg.CONNECT, lg.UPLOAD, lg.MOVE):
            assert console.press(button)
            for _ in range(30):
                mcu.advance(0.01)
                console.tick()
        assert console.mode.name == "READY"
        replies = [server.submit({"button": b}) for b in (lg.STOP, lg.START)]  # one loop's worth
        server.sync()
        assert [f.result()["ok"] for f in replies] == [True, True]
        assert mcu.sent[-2:] == ["START_SWING", "STOP"]  # the swing is stopped after its catch
    finally:
        server.close()
        log.close()


def test_a_dead_view_is_reported_and_restarted_while_stop_works(tmp_path):
    """However Meshcat's process ends (here: killed), the console says so, Stop acts, and the view comes
    back behind the same proxy address."""
    with running_console(tmp_path, view=True) as (server, path):
        first = wait_state(server, lambda s: s["view"]["port"], timeout_s=60)["view"]["port"]
        assert command(server, {"button": lg.CONNECT})[1]["ok"] is True
        wait_state(server, lambda s: s["link"] == "up" and s["mode"] == "IDLE")
        old = server.view
        old.process.kill()
        s = wait_state(server, lambda s: not s["view"]["up"])
        assert "Meshcat process ended" in s["view"]["message"] and "Stop works" in s["view"]["message"]
        status, reply = command(server, {"button": lg.STOP})
        assert status == 200 and reply["ok"] is True
        wait_state(server, lambda s: s["view"]["up"] and s["view"]["port"], timeout_s=60)
        assert server.view is not old and old.process.poll() is not None
        views = [e for e in lines(path) if e["event"] == "view"]
        assert [e["state"] for e in views] == ["down", "restarted"]
        assert "restarts in 2 s" in views[0]["message"]
        origin = f"http://127.0.0.1:{server.port}"
        scene = asyncio.run(_read_some(f"ws://127.0.0.1:{server.port}/meshcat/?token={TOKEN}", origin, 3))
        assert all(msgpack.unpackb(m)["type"].startswith(("set_", "delete")) for m in scene)
        assert [e["reply"] for e in lines(path) if e["event"] == "result"] == ["ACK", "ACK"]
        print(f"view port {first} -> {server.view.port}")
