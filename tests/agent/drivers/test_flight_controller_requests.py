"""When the driver asks the FC for its IMU (MAV_CMD_SET_MESSAGE_INTERVAL), on a virtual clock."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from agent.drivers.mavlink_requests import (
    ACK_TIMEOUT_S,
    REQUEST_PERIOD_S,
    MessageIntervalRequests,
    refused,
    result_name,
)

HIGHRES, ATTITUDE, SCALED = 105, 30, 26
MS = 1_000_000
OK = mavlink.MAV_RESULT_ACCEPTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
PERIOD_NS = round(REQUEST_PERIOD_S * 1e9)
TIMEOUT_NS = round(ACK_TIMEOUT_S * 1e9)


def test_one_command_in_flight_each_ack_to_its_own() -> None:
    r = MessageIntervalRequests([HIGHRES, ATTITUDE], 10_000)
    assert r.next_command(0, flowing=False) == (HIGHRES, 0)
    assert r.next_command(1 * MS, flowing=False) is None  # waits for the answer
    assert r.on_ack(UNSUPPORTED, 2 * MS) == HIGHRES
    assert r.next_command(3 * MS, flowing=False) == (ATTITUDE, 0)
    assert r.on_ack(OK, 4 * MS) == ATTITUDE
    assert r.results == {HIGHRES: UNSUPPORTED, ATTITUDE: OK}
    assert r.on_ack(OK, 5 * MS) is None  # nothing in flight: not ours to attribute


def test_rounds_every_period_while_not_flowing_and_none_once_it_flows() -> None:
    r = MessageIntervalRequests([HIGHRES, ATTITUDE], 10_000)
    for t in (0, 1 * MS):
        r.next_command(t, flowing=False)
        r.on_ack(OK, t + MS // 2)
    assert r.next_command(PERIOD_NS - MS, flowing=False) is None  # not yet
    assert r.next_command(PERIOD_NS, flowing=False) == (HIGHRES, 1)  # a resend: confirmation 1
    r.on_ack(OK, PERIOD_NS + MS)
    assert r.next_command(PERIOD_NS + 2 * MS, flowing=False) == (ATTITUDE, 1)
    r.on_ack(OK, PERIOD_NS + 3 * MS)
    for k in range(2, 6):  # flowing and everything answered: quiet
        assert r.next_command(k * PERIOD_NS, flowing=True) is None


def test_no_answer_times_out_and_is_asked_again_even_while_flowing() -> None:
    r = MessageIntervalRequests([HIGHRES, ATTITUDE], 10_000)
    r.next_command(0, flowing=False)
    r.on_ack(OK, MS)
    assert r.next_command(2 * MS, flowing=False) == (ATTITUDE, 0)
    assert r.next_command(2 * MS + TIMEOUT_NS - 1, flowing=False) is None
    assert r.next_command(2 * MS + TIMEOUT_NS, flowing=True) is None  # timed out; round done
    assert r.results[ATTITUDE] is None and r.changed
    assert result_name(r.results[ATTITUDE]) == "no_answer"
    assert r.next_command(PERIOD_NS, flowing=True) == (ATTITUDE, 1)  # only the unanswered one


def test_in_progress_waits_and_a_fallback_joins_the_round() -> None:
    r = MessageIntervalRequests([HIGHRES], 10_000)
    r.next_command(0, flowing=False)
    assert r.on_ack(mavlink.MAV_RESULT_IN_PROGRESS, TIMEOUT_NS - MS) is None
    assert r.next_command(TIMEOUT_NS + MS, flowing=False) is None  # still waiting, not timed out
    assert r.on_ack(UNSUPPORTED, TIMEOUT_NS + 2 * MS) == HIGHRES
    r.add(SCALED)
    assert r.next_command(TIMEOUT_NS + 3 * MS, flowing=False) == (SCALED, 0)


def test_result_names_and_refusals() -> None:
    assert result_name(UNSUPPORTED) == "unsupported"
    assert result_name(mavlink.MAV_RESULT_TEMPORARILY_REJECTED) == "temporarily_rejected"
    assert result_name(250) == "result_250"
    assert refused(UNSUPPORTED) and refused(mavlink.MAV_RESULT_DENIED)
    assert not refused(OK) and not refused(None) and not refused(mavlink.MAV_RESULT_IN_PROGRESS)
