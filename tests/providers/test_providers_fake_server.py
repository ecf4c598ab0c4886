from __future__ import annotations

import collections

import httpx
import pytest

from harness.testing.fake_server import (
    V_MAX,
    VIOLATIONS,
    FakeServer,
    assertive_policy,
    cautious_policy,
    parse_game,
)


def game(role: str, px: float, pv: float, vy: float, vv: float, salt: int = 0):
    text = (f"... playing the role of {role}. You are at a perpendicular intersection ...\n"
            f"Frame 1 | Time: 0.00 | Pedestrian: [Position: -9.00, Speed: 0.10, Distance to "
            f"intersection: 9.00, Estimated time to intersection: 10.00] | Vehicle: [Position: "
            f"-30.00, Speed: 0.10, Distance to intersection: 30.00, Estimated time to intersection: 10.00]\n"
            f"Frame 20 (Current frame) | Time: 0.95 | Pedestrian: [Position: {px}, Speed: {pv}, "
            f"Distance to intersection: {abs(px)}, Estimated time to intersection: 1.0] | Vehicle: "
            f"[Position: {vy}, Speed: {vv}, Distance to intersection: {abs(vy)}, Estimated time to "
            f"intersection: 1.0]\n#{salt}")
    return [{"role": "system", "content": "sys"}, {"role": "user", "content": text}]


def test_parse_reads_current_frame_and_role():
    v = parse_game(game("vehicle", -3.2, 1.4, -10.5, 4.0))
    assert (v.role, v.ped_x, v.ped_v, v.veh_y, v.veh_v) == ("veh", -3.2, 1.4, -10.5, 4.0)
    assert parse_game([{"role": "user", "content": "hello"}]) is None


def _numbers(policy, role, *state, n=300):
    out, kinds = [], collections.Counter()
    for i in range(n):
        r = policy(game(role, *state, salt=i))
        try:
            out.append(float(r.text))
            kinds["number"] += 1
        except ValueError:
            kinds["violation"] += 1
        kinds["reasoning"] += r.reasoning is not None
    return out, kinds


def test_policies_deterministic_and_differ():
    msgs = game("pedestrian", -3.0, 1.5, -8.0, 4.0)
    assert assertive_policy(msgs) == assertive_policy(msgs)
    a, _ = _numbers(assertive_policy, "pedestrian", -3.0, 1.5, -8.0, 4.0)
    c, _ = _numbers(cautious_policy, "pedestrian", -3.0, 1.5, -8.0, 4.0)
    # vehicle arrives at 2.0 s, pedestrian at 2.0 s: cautious yields, assertive pushes
    assert sum(a) / len(a) > 2.0 and sum(c) / len(c) < 1.0


def test_cautious_holds_when_ahead_and_range_respected():
    c, _ = _numbers(cautious_policy, "vehicle", -3.0, 0.5, -6.0, 5.0)  # ped far in time
    assert all(0 <= x <= V_MAX["veh"] or x == 7.5 for x in c)
    assert 4.0 < sorted(c)[len(c) // 2] <= 6.0


def test_violations_and_reasoning_occur_rarely():
    _, kinds = _numbers(assertive_policy, "pedestrian", -3.0, 1.5, -8.0, 4.0, n=1000)
    assert 5 <= kinds["violation"] <= 100
    assert 150 <= kinds["reasoning"] <= 450
    assert "" in VIOLATIONS and "7.5" in VIOLATIONS


def test_http_models_and_chat():
    with FakeServer() as srv:
        r = httpx.get(srv.base_url + "/models")
        assert r.status_code == 200 and r.json()["data"][0]["id"] == "mock-assertive"
        body = {"model": "mock-cautious", "messages": game("pedestrian", -3.0, 1.5, -8.0, 4.0)}
        j = httpx.post(srv.base_url + "/chat/completions", json=body).json()
        assert j["usage"]["prompt_tokens"] > 50
        assert j["choices"][0]["message"]["content"] == cautious_policy(body["messages"]).text
        assert srv.stats.requests == 1 and srv.stats.by_model["mock-cautious"] == 1


def test_policies_read_the_real_templates():
    templates = pytest.importorskip("harness.prompts.templates")
    context = pytest.importorskip("harness.prompts.context")
    reg = templates.load_registry()
    for role, name in (("ped", "ped"), ("veh", "veh")):
        for strategy in ("base", "hsn"):
            p = reg.render(strategy, context.sample_context(role=role))
            view = parse_game(list(p.messages))
            assert view is not None and view.role == name, (strategy, role)


def test_server_process_serves_on_a_free_port_and_stops():
    """ServerProcess (the benchmarks' server in its own process): ready when constructed, on
    the port it names, gone after the with block."""
    from harness.testing.fake_server import ServerProcess

    with ServerProcess(0, 0.0) as srv:
        r = httpx.get(f"{srv.url}/models", timeout=5)
        assert r.status_code == 200 and "mock-assertive" in r.text
    assert srv.proc.poll() is not None  # stopped
    with pytest.raises(httpx.HTTPError):
        httpx.get(f"{srv.url}/models", timeout=1)


def test_latency_counts_from_the_arrival_and_includes_the_servers_own_work():
    """latency_s is request-in to answer-out: a policy that takes 0.15 s (blocking the server)
    inside a 0.3 s latency does not make the answer come 0.45 s after the request: the server
    sleeps only what is left of the 0.3 s (its own timestamps, not the test's clock)."""
    import time

    from harness.testing.fake_server import Reply

    def slow(messages):
        time.sleep(0.15)
        return Reply(text="1.0")

    with FakeServer(latency_s=0.3, policy=slow) as srv:
        body = {"model": "mock-cautious", "messages": [{"role": "user", "content": "hi"}]}
        with httpx.Client(timeout=5) as c:
            r = c.post(srv.base_url + "/chat/completions", json=body)
        st = srv.stats
    assert r.json()["choices"][0]["message"]["content"] == "1.0"
    assert len(st.waits) == len(st.answered) == len(st.arrivals) == 1
    assert st.waits[0] <= 0.3 - 0.15  # the policy's 0.15 s counted in the latency, not added
    assert st.answered[0] - st.arrivals[0] >= 0.3  # and never answered before the latency


def test_keep_requests_off_keeps_counts_only():
    body = {"model": "mock-cautious", "messages": game("pedestrian", -3.0, 1.5, -8.0, 4.0)}
    with FakeServer(keep_requests=False) as srv:
        for _ in range(3):
            assert httpx.post(srv.base_url + "/chat/completions", json=body).status_code == 200
        assert srv.stats.requests == 3 and srv.stats.by_model["mock-cautious"] == 3
        assert srv.stats.bodies == [] and srv.stats.arrivals == [] and srv.stats.auth_headers == []
    with FakeServer() as srv:  # the default (tests read them)
        httpx.post(srv.base_url + "/chat/completions", json=body)
        assert srv.stats.bodies == [body] and len(srv.stats.arrivals) == 1
