"""``service.embedded_redis``: starts a loopback Redis only when none answers, stops only its own."""
import pytest
import redis

from service import embedded_redis
from service_helpers import free_port


def test_ensure_and_stop(tmp_path, redis_url):
    url = f"redis://127.0.0.1:{free_port()}/0"
    assert embedded_redis.ensure(url, tmp_path, persist=False)
    assert redis.Redis.from_url(url).ping()
    assert not embedded_redis.ensure(url, tmp_path)  # already answering: nothing started
    assert embedded_redis.stop(url, tmp_path)
    assert not embedded_redis.answers(url)
    assert not embedded_redis.stop(url, tmp_path)

    # a server it did not start (the session's) is left alone
    assert not embedded_redis.ensure(redis_url, tmp_path)
    assert not embedded_redis.stop(redis_url, tmp_path)
    assert embedded_redis.answers(redis_url)


def test_never_started_off_loopback(tmp_path):
    with pytest.raises(SystemExit, match="only started on loopback"):
        embedded_redis.ensure("redis://192.0.2.1:6379/0", tmp_path)
