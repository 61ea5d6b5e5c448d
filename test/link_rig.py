"""A bridge link and an autopilot stand-in on a virtual clock, for the link tests.

Subclasses build ``self.link`` and ``self.ap`` (each with ``close()``) and ``step(step_s)``
(one iteration of both ends, then ``self._t += step_s``); this gives the clock, ``run``
and ``close``. ``factory(cls)`` makes a fixture body that builds rigs and closes them all
after the test.
"""


class VirtualClockRig:
    """The clock (``now()``, from 1000 s) and the loop over ``step`` (module docstring)."""

    def __init__(self) -> None:
        self._t = 1000.0

    def now(self) -> float:
        """Return the virtual time, s."""
        return self._t

    def step(self, step_s: float = 0.002) -> None:
        raise NotImplementedError

    def run(self, duration_s, until=None, step_s=0.002):
        """Step both ends for ``duration_s`` of virtual time or until ``until()``."""
        end = self._t + duration_s
        while self._t < end - 1e-9:
            self.step(step_s)
            if until is not None and until():
                return True
        return until() if until is not None else True

    def close(self) -> None:
        self.link.close()
        self.ap.close()


def factory(cls):
    """Yield a function building ``cls(*args, **kwargs)``; close every one built after."""
    made = []

    def make(*args, **kwargs):
        rig = cls(*args, **kwargs)
        made.append(rig)
        return rig
    yield make
    for rig in made:
        rig.close()
