from __future__ import annotations

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from shared import keys


def test_topic_key_follows_design_example() -> None:
    assert keys.topic_key("d1", "/tam/pose") == "tam/d1/tam/pose"
    assert keys.liveliness_key("d1") == "tam/d1/alive"
    assert keys.command_key("d1", "calibration") == "tam/d1/cmd/calibration"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "d 1", "x" * 65, "../etc"])
def test_bad_drone_ids_are_refused(bad: str) -> None:
    with pytest.raises(keys.ZenohKeyError):
        keys.topic_key(bad, "/scan")


@pytest.mark.parametrize("bad", ["scan", "/", "//scan", "/scan/", "/a b"])
def test_bad_topics_are_refused(bad: str) -> None:
    with pytest.raises(keys.ZenohKeyError):
        keys.topic_key("d1", bad)


_segment = st.from_regex(r"[A-Za-z0-9_]{1,8}", fullmatch=True)


@given(
    drone=st.from_regex(r"[A-Za-z0-9_-]{1,16}", fullmatch=True),
    segments=st.lists(_segment, min_size=1, max_size=4),
)
def test_parse_inverts_topic_key(drone: str, segments: list[str]) -> None:
    topic = "/" + "/".join(segments)
    assume(segments[0] not in ("alive", "cmd"))
    assert keys.parse_topic_key(keys.topic_key(drone, topic)) == (drone, topic)


@pytest.mark.parametrize(
    "key", ["tam/d1/alive", "tam/d1/cmd/calibration", "other/d1/scan", "tam/d1"]
)
def test_non_data_keys_are_not_parsed_as_topics(key: str) -> None:
    with pytest.raises(keys.ZenohKeyError):
        keys.parse_topic_key(key)


def test_selectors() -> None:
    assert keys.all_topics_selector("d1") == "tam/d1/**"
    assert keys.all_topics_selector() == "tam/*/**"
