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


def test_make_up_warns_about_a_redis_that_does_not_persist(tmp_path, redis_url, capsys):
    """`ensure` on a Redis that answers but keeps neither snapshots nor an append-only file (the session's) says
    so on stderr; its own (append-only) passes without a word."""
    assert embedded_redis.main(["ensure", "--url", redis_url, "--run-dir", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "already answering" in out.out
    assert f"redis: WARNING: the Redis at {redis_url} does not persist (save '', appendonly no)" in out.err

    url = f"redis://127.0.0.1:{free_port()}/0"
    assert embedded_redis.ensure(url, tmp_path)  # persistent, as make up starts it
    try:
        assert embedded_redis.persistence_warning(url) is None
        assert embedded_redis.main(["ensure", "--url", url, "--run-dir", str(tmp_path)]) == 0
        assert capsys.readouterr().err == ""
    finally:
        embedded_redis.stop(url, tmp_path)
