"""The commands' error handler: SIGTERM stops the work however it arrives."""

from __future__ import annotations

import os
import signal
import time
import weakref

import pytest

from topotorch.cli._guard import guarded


def test_a_sigterm_handled_inside_a_weakref_callback_still_stops_the_work():
    """Python ignores an exception raised in a weakref callback: a SIGTERM handled there
    would be lost and the run would go on to finish as if never stopped."""
    reached = []

    def work():
        class Thing:
            pass

        def on_collect(ref):
            os.kill(os.getpid(), signal.SIGTERM)  # handled at the callback's next step
            reached.append("callback")

        thing = Thing()
        ref = weakref.ref(thing, on_collect)
        del thing  # the callback runs here
        assert ref() is None
        for _ in range(200):  # the stop must come here, not be swallowed
            time.sleep(0.005)
        reached.append("finished")

    held = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with pytest.raises(SystemExit) as done:
            guarded(work)
    finally:
        signal.signal(signal.SIGTERM, held)
    assert done.value.code == 128 + signal.SIGTERM
    assert "finished" not in reached
