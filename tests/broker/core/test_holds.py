from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from broker.core.holds import HoldBook, HoldCaps

CAPS = HoldCaps(request_s=10.0, stop_total_s=30.0)


def test_a_hold_lasts_its_request_cap_and_is_renewable() -> None:
    book = HoldBook(CAPS)
    book.begin_stop(0.0)
    assert book.request("a", 0.0) == 10.0
    assert book.held(9.9)
    assert not book.held(10.0)
    assert book.request("a", 9.0) == 19.0


def test_no_renewal_passes_the_stop_cap() -> None:
    book = HoldBook(CAPS)
    book.begin_stop(0.0)
    assert book.request("a", 25.0) == 30.0
    assert book.request("a", 30.0) is None
    assert not book.held(30.0)


def test_door_is_held_while_any_holder_holds() -> None:
    book = HoldBook(CAPS)
    book.begin_stop(0.0)
    book.request("a", 0.0)
    book.request("b", 5.0)
    book.release("a")
    assert book.held(12.0)
    assert book.expire(15.0) == ["b"]
    assert not book.held(15.0)


ops = st.lists(
    st.tuples(
        st.sampled_from(["request", "release", "expire", "new_stop"]),
        st.sampled_from(["a", "b", "c"]),
        st.floats(min_value=0.0, max_value=5.0),
    ),
    max_size=60,
)


@given(ops)
def test_no_hold_outlives_its_cap(sequence) -> None:
    book = HoldBook(CAPS)
    now = 0.0
    book.begin_stop(now)
    for op, holder, dt in sequence:
        now += dt
        if op == "request":
            until = book.request(holder, now)
            if until is not None:
                assert until <= now + CAPS.request_s
                assert book.stop_started_at is not None
                assert until <= book.stop_started_at + CAPS.stop_total_s
        elif op == "release":
            book.release(holder)
        elif op == "expire":
            book.expire(now)
        else:
            book.begin_stop(now)
        assert book.stop_started_at is not None
        cap = book.stop_started_at + CAPS.stop_total_s
        assert all(until <= cap for until in book.grants.values())
        assert not book.held(cap)
