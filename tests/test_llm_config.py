"""One LLM configuration (issue 30): ``harness.runs.llm.LLMConfig`` embedded in ``RunConfig``
and in the closed loop's ``LLMOptions``; the one place a provider client is built."""

from __future__ import annotations

import pytest

import harness
from harness.closedloop.llm import LLMOptions
from harness.runs.llm import LLMConfig


def test_run_config_embeds_the_llm_config_and_keeps_its_flat_names():
    flat = harness.RunConfig(models="mock-*", offline=True, concurrency=4, use_cache=False)
    embedded = harness.RunConfig(models="mock-*", llm=LLMConfig(offline=True, concurrency=4,
                                                                use_cache=False))
    as_dict = harness.RunConfig(models="mock-*", llm={"offline": True, "concurrency": 4,
                                                      "use_cache": False})
    assert flat == embedded == as_dict
    assert flat.llm == LLMConfig(offline=True, concurrency=4, use_cache=False)
    assert harness.RunConfig(llm={"backend": "echo-x"}).llm_backend == "echo-x"
    with pytest.raises(ValueError, match="disagree"):
        harness.RunConfig(offline=False, llm={"offline": True})
    with pytest.raises(ValueError, match="concurrency"):
        harness.RunConfig(llm={"concurrency": 0})


def test_the_closed_loop_options_are_the_llm_config():
    opts = LLMOptions(offline=True, strict_protocol=True, paper_threshold=True)
    assert isinstance(opts, LLMConfig)
    assert opts.llm_config() == LLMConfig(offline=True, strict_protocol=True)
    assert set(LLMConfig.model_fields) < set(LLMOptions.model_fields)


def test_the_one_client_applies_the_overrides(tmp_path):
    from harness.providers.backends import ModelBackends, UnknownBackend

    cfg = LLMConfig(concurrency=3, rpm=60, offline=True, cassettes=tmp_path / "cas")
    client = cfg.client()
    try:
        assert {m.concurrency for m in client.registry.models} == {3}
        assert {m.rpm for m in client.registry.models} == {60}
        assert client.offline and client.record_mode == "none" and not client.use_cache
        assert client.cassette_dir == tmp_path / "cas"
        assert isinstance(client.backend, ModelBackends)
    finally:
        client.close()
    with pytest.raises(UnknownBackend, match="unknown backend 'nope'"):
        LLMConfig(backend="nope").load_registry()


@pytest.mark.parametrize("kw, mode, effective", [
    ({"record_mode": "new"}, "new_episodes", "new_episodes"),
    ({"record_mode": "all"}, "all", "all"),
    ({"record_mode": "once", "offline": True}, "once", "none"),
])
def test_run_config_and_llm_config_read_the_record_mode_alike(kw, mode, effective):
    for cfg in (harness.RunConfig(**kw), LLMConfig(**kw), LLMOptions(**kw)):
        assert cfg.record_mode == mode and cfg.effective_record_mode() == effective
