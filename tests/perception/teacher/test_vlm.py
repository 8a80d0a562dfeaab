"""The chat-completions client against a real scripted server on loopback."""

from __future__ import annotations

import base64
import random

import cv2
import numpy as np
import pytest

from coglance.perception.teacher.errors import (
    TeacherError,
    VlmRejected,
    VlmRequestError,
    VlmTimeout,
)
from coglance.perception.teacher.vlm import (
    ChatClient,
    VlmConfig,
    chat_completions_url,
    encode_image,
    image_message,
)
from tests.perception.teacher.scripted import Reply, ScriptedVlmServer, scene_image


def client(server: ScriptedVlmServer, sleeps: list[float] | None = None, **kw) -> ChatClient:
    cfg = VlmConfig(
        endpoint=server.base_url,
        model="scripted-vlm",
        api_key="sk-test-123",
        timeout_s=kw.pop("timeout_s", 5.0),
        max_retries=kw.pop("max_retries", 2),
        backoff_initial_s=0.5,
        backoff_max_s=4.0,
        **kw,
    )
    record = sleeps if sleeps is not None else []
    return ChatClient(cfg, sleep=record.append, rng=random.Random(1))


def test_request_is_an_openai_chat_completion_with_a_data_url_image() -> None:
    img = encode_image(scene_image())
    with ScriptedVlmServer(["hello"]) as srv, client(srv, temperature=0.2) as c:
        reply = c.complete([image_message("describe", img, detail="high")])
    req = srv.requests[0]
    assert req.path == "/v1/chat/completions"
    assert req.headers["Authorization"] == "Bearer sk-test-123"
    assert req.body["model"] == "scripted-vlm" and req.body["temperature"] == 0.2
    assert "max_completion_tokens" not in req.body
    content = req.body["messages"][0]["content"]
    assert content[0] == {"type": "text", "text": "describe"}
    url = content[1]["image_url"]["url"]
    assert content[1]["image_url"]["detail"] == "high"
    assert url.startswith("data:image/jpeg;base64,")
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), 1)
    assert decoded.shape == scene_image().shape
    assert reply.text == "hello" and reply.attempts == 1
    assert (reply.prompt_tokens, reply.completion_tokens) == srv.reported[0]
    assert reply.total_tokens == sum(srv.reported[0])
    assert reply.latency_s >= 0 and reply.finish_reason == "stop"


def test_server_errors_and_rate_limits_are_retried_with_backoff() -> None:
    sleeps: list[float] = []
    script = [Reply(status=503), Reply(status=429, retry_after="3"), Reply("ok")]
    with ScriptedVlmServer(script) as srv, client(srv, sleeps) as c:
        reply = c.complete([image_message("hi", None)])
    assert reply.text == "ok" and reply.attempts == 3 and len(srv.requests) == 3
    assert len(sleeps) == 2
    assert 0.25 <= sleeps[0] < 0.5  # initial 0.5 s with jitter in [0.5, 1)
    assert sleeps[1] == pytest.approx(3.0)  # Retry-After honoured (under the 4 s cap)


def test_a_timeout_is_retried_and_counted() -> None:
    script = [Reply("late", delay_s=1.5), Reply("on time")]
    with ScriptedVlmServer(script) as srv, client(srv, timeout_s=0.3) as c:
        reply = c.complete([image_message("hi", None)])
    assert reply.text == "on time" and reply.attempts == 2


def test_timeouts_on_every_attempt_raise_vlm_timeout() -> None:
    script = [Reply("late", delay_s=1.0), Reply("late", delay_s=1.0)]
    with (
        ScriptedVlmServer(script) as srv,
        client(srv, timeout_s=0.2, max_retries=1) as c,
        pytest.raises(VlmTimeout) as info,
    ):
        c.complete([image_message("hi", None)])
    assert info.value.attempts == 2 and "0.2 s" in str(info.value)


def test_client_errors_are_not_retried() -> None:
    with (
        ScriptedVlmServer([Reply(status=401), Reply("never")]) as srv,
        client(srv) as c,
        pytest.raises(VlmRejected) as info,
    ):
        c.complete([image_message("hi", None)])
    assert len(srv.requests) == 1
    assert info.value.status == 401 and info.value.fatal
    assert "API key" in str(info.value) and "scripted failure" in str(info.value)


def test_persistent_server_errors_raise_with_the_status() -> None:
    with (
        ScriptedVlmServer([Reply(status=500)] * 3) as srv,
        client(srv) as c,
        pytest.raises(VlmRequestError) as info,
    ):
        c.complete([image_message("hi", None)])
    assert not isinstance(info.value, VlmTimeout)
    assert info.value.status == 500 and info.value.attempts == 3


def test_a_body_that_is_not_a_completion_is_retried() -> None:
    script = [Reply(raw_body="<html>proxy</html>"), Reply("fine")]
    with ScriptedVlmServer(script) as srv, client(srv) as c:
        assert c.complete([image_message("hi", None)]).text == "fine"


def test_missing_usage_is_none_not_zero() -> None:
    with ScriptedVlmServer([Reply("x", usage=False)]) as srv, client(srv) as c:
        reply = c.complete([image_message("hi", None)])
    assert reply.prompt_tokens is None and reply.total_tokens is None


def test_config_from_environment_and_its_errors() -> None:
    env = {
        "COGLANCE_VLM_ENDPOINT": "https://example.invalid/v1/",
        "COGLANCE_VLM_MODEL": "m",
        "MY_KEY": "secret",
    }
    cfg = VlmConfig.from_env(env, api_key_env="MY_KEY")
    assert cfg.endpoint.startswith("https://") and cfg.api_key == "secret"
    assert "secret" not in repr(cfg)
    assert VlmConfig.from_env(env, model="other").model == "other"
    assert VlmConfig.from_env(env).api_key is None  # COGLANCE_VLM_API_KEY unset
    with pytest.raises(TeacherError, match="COGLANCE_VLM_ENDPOINT"):
        VlmConfig.from_env({})
    with pytest.raises(TeacherError, match="COGLANCE_VLM_MODEL"):
        VlmConfig.from_env({"COGLANCE_VLM_ENDPOINT": "http://127.0.0.1:1/v1"})
    with pytest.raises(TeacherError, match="http"):
        VlmConfig(endpoint="ftp://x", model="m")
    assert chat_completions_url("http://h/v1/") == "http://h/v1/chat/completions"
    assert chat_completions_url("http://h/v1/chat/completions") == "http://h/v1/chat/completions"


def test_images_are_downsized_on_request_only() -> None:
    big = np.zeros((600, 800, 3), np.uint8)
    assert encode_image(big).width_px == 800
    small = encode_image(big, max_side_px=400, fmt="png")
    assert (small.width_px, small.height_px, small.mime) == (400, 300, "image/png")
    with pytest.raises(TeacherError):
        encode_image(np.zeros((4, 4), np.uint8))
