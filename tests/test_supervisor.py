"""The supervisor's restart policy on a fake clock: backoff, restart limits, on-failure versus
always, nothing restarted once the run is over; then the real supervisor (a Zenoh router session,
real child processes) stepped on the same fake clock."""

from __future__ import annotations

import json

import pytest
from conftest import FakeClock, free_port

from swarm.core import keys
from swarm.core.lifecycle import Restart
from swarm.runtime.runs import PROCESSES_FILE
from swarm.runtime.supervisor import ChildState, ProcSpec, Supervisor, after_exit

# children are `python -m swarm COMMAND ARGS`: an unknown command exits with 1 at once (a user
# error), `ps --help` with 0
FAILS = ("no-such-command", ())
SUCCEEDS = ("ps", ("--help",))



def spec(restart: Restart, what=FAILS, max_restarts: int = 3, backoff_s: float = 0.5) -> ProcSpec:
    command, args = what
    return ProcSpec("child", command, args, keys.Role.UAV, "0", restart=restart, max_restarts=max_restarts,
                    backoff_s=backoff_s)


def test_backoff_doubles_until_the_limit():
    s = spec(Restart.ON_FAILURE, max_restarts=3, backoff_s=0.5)
    clock = FakeClock()
    due = []
    for restarts in range(4):
        clock.t = 10.0 * restarts
        state, at = after_exit(s, 1, restarts, True, clock.now_s())
        due.append((state, None if at is None else at - clock.now_s()))
    assert due == [(ChildState.RESTARTING, 0.5), (ChildState.RESTARTING, 1.0), (ChildState.RESTARTING, 2.0),
                   (ChildState.EXITED, None)]


@pytest.mark.parametrize("policy, code, restarted", [
    (Restart.NEVER, 1, False), (Restart.NEVER, 0, False), (Restart.NEVER, -9, False),
    (Restart.ON_FAILURE, 1, True), (Restart.ON_FAILURE, -9, True), (Restart.ON_FAILURE, 0, False),
    (Restart.ALWAYS, 0, True), (Restart.ALWAYS, 1, True),
])
def test_which_exits_are_restarted(policy, code, restarted):
    state, at = after_exit(spec(policy), code, 0, True, 5.0)
    assert (state is ChildState.RESTARTING) is restarted
    assert at == (5.5 if restarted else None)


def test_nothing_is_restarted_once_the_run_is_over():
    for policy in (Restart.ON_FAILURE, Restart.ALWAYS):
        assert after_exit(spec(policy), 1, 0, False, 5.0) == (ChildState.EXITED, None)


def test_states_are_written_as_plain_words():
    assert [s.value for s in ChildState] == ["running", "exited", "restarting", "stopped"]
    assert f"{ChildState.RESTARTING}" == "restarting" and json.dumps(ChildState.EXITED) == '"exited"'


@pytest.fixture
def supervisor(tmp_path):
    clock = FakeClock()
    sup = Supervisor("sup-test", tmp_path, (f"tcp/127.0.0.1:{free_port()}",), clock)
    try:
        yield sup, clock
    finally:
        sup.stop(grace_s=0.5)
        sup.close()


def _exit_and_poll(sup: Supervisor) -> list[str]:
    sup.children["child"].proc.wait(30)
    return sup.poll()


def _table(sup: Supervisor) -> dict:
    rows = json.loads((sup.run_dir / PROCESSES_FILE).read_text())["processes"]
    return {r["name"]: r for r in rows}["child"]


def test_a_failing_child_is_restarted_on_the_clock_then_given_up(supervisor):
    sup, clock = supervisor
    first = sup.spawn(spec(Restart.ON_FAILURE, max_restarts=2, backoff_s=0.5)).pid
    assert _exit_and_poll(sup) == [f"child (pid {first}) exited with 1, restarts so far 0, now restarting"]
    assert _table(sup)["state"] == "restarting"
    clock.t = 0.49
    assert sup.poll() == []  # not due yet: nothing is started before the backoff has passed
    clock.t = 0.5
    (line,) = sup.poll()
    second = sup.children["child"].pid
    assert second != first and line == f"child: restarted as pid {second}, restarts so far 1"
    assert _exit_and_poll(sup)[0].endswith("restarts so far 1, now restarting")
    clock.t = 0.5 + 0.99
    assert sup.poll() == []  # the second backoff is twice the first
    clock.t = 1.5
    sup.poll()
    assert sup.children["child"].restarts == 2
    assert _exit_and_poll(sup)[0].endswith("restarts so far 2, now exited")  # max_restarts reached
    clock.t = 100.0
    assert sup.poll() == [] and sup.children["child"].state is ChildState.EXITED
    assert sup.children["child"].exit_codes == [1, 1, 1]
    assert _table(sup) == {"name": "child", "pid": sup.children["child"].pid, "exit_code": 1,
                           "state": "exited", "restarts": 2}


def test_on_failure_leaves_a_clean_exit_and_always_restarts_it(supervisor):
    sup, clock = supervisor
    sup.spawn(spec(Restart.ON_FAILURE, what=SUCCEEDS))
    assert _exit_and_poll(sup)[0].endswith("exited with 0, restarts so far 0, now exited")
    sup.spawn(spec(Restart.ALWAYS, what=SUCCEEDS, backoff_s=0.25))
    assert _exit_and_poll(sup)[0].endswith("exited with 0, restarts so far 0, now restarting")
    clock.t = 0.25
    assert sup.poll()[0].startswith("child: restarted as pid")


def test_a_run_that_is_over_restarts_nothing_and_stop_cancels_a_pending_restart(supervisor):
    sup, clock = supervisor
    sup.spawn(spec(Restart.ALWAYS))
    _exit_and_poll(sup)
    assert sup.children["child"].state is ChildState.RESTARTING
    sup.stop(["child"], grace_s=0.5)  # the run ends while a restart is pending
    clock.t = 10.0
    assert sup.poll() == [] and sup.children["child"].state is ChildState.STOPPED
    sup.restarts_enabled = False
    sup.spawn(spec(Restart.ALWAYS))
    assert _exit_and_poll(sup)[0].endswith("now exited")
