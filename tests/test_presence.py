"""A process's hellos (swarm/presence.py Greeter): said once a second, sooner by at most HELLO_EARLY_S."""

from hypothesis import given
from hypothesis import strategies as st

from swarm.messages import Hello
from swarm.presence import HELLO_EARLY_S, HELLO_S, Greeter


class Said:
    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)


@given(st.lists(st.floats(min_value=0.001, max_value=0.6), min_size=1, max_size=300))
def test_a_loop_that_says_hello_when_it_wakes_anyway_stays_within_the_worlds_budget(waits):
    """A loop waking after each of `waits` (s), saying a hello due before its next look at once:
    hellos at least HELLO_S - HELLO_EARLY_S apart (at most two in any second, the world's
    HELLOS_PER_S), and never one more than a wait late."""
    said, now, times = Said(), 100.0, []
    greet = Greeter(said, "robot", 3)   # type: ignore[arg-type]  # a publisher is anything with put
    for wait in waits:
        before = len(said.payloads)
        greet(None, now, early=wait)
        if len(said.payloads) > before:
            times.append(now)
        now += min(wait, greet.due(now))
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert times and times[0] == 100.0
    assert all(HELLO_S - HELLO_EARLY_S - 1e-9 <= gap <= HELLO_S + 1e-9 for gap in gaps), gaps
    for second in {int(t) for t in times}:
        assert sum(second <= t < second + 1 for t in times) <= 2
    assert Hello.unpack(said.payloads[0]).robot == 3
