"""EnergyPlus in a child process: a crash is an error that says so, nothing is left behind.

Each test points the temporary folder at its own ``tmp_path`` and checks that no
``toolkit-eplus-*`` or ``toolkit-idf-*`` folder and no child process is left.
"""
import faulthandler
import json
import logging
import multiprocessing
import os
import resource
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time

import numpy as np
import pytest

import plants
from plants import child_process
from plants.datacenter import eplus
from plants.datacenter.building import build_official_epjson
from plants.datacenter.eplus import EnergyPlusError, engine_version

HOLD = np.array([16.0, 16.0, 7.0, 7.0])


@pytest.fixture(autouse=True)
def temp_dir(tmp_path, monkeypatch):
    """Temporary folders in ``tmp_path``; no core dumps from the crashes provoked here."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    soft, hard = resource.getrlimit(resource.RLIMIT_CORE)
    resource.setrlimit(resource.RLIMIT_CORE, (0, hard))
    yield tmp_path
    resource.setrlimit(resource.RLIMIT_CORE, (soft, hard))


@pytest.fixture
def quiet_crash():
    """No "Fatal Python error" dump from a child crashing on purpose: pytest enables
    faulthandler, which a forked child inherits."""
    enabled = faulthandler.is_enabled()
    faulthandler.disable()
    yield
    if enabled:
        faulthandler.enable(file=sys.__stderr__)


def left_behind(folder):
    """Folders of the plant's left in ``folder``, and child processes still running."""
    folders = sorted(p.name for p in folder.iterdir() if p.name.startswith("toolkit-"))
    return folders, multiprocessing.active_children()


def crashing_model() -> dict:
    """The official building without the lights' schedule, which it still references: plain
    EnergyPlus 25.2 segfaults on it (exit code -11) after reporting the missing schedule."""
    model = build_official_epjson(engine_version())
    del model["Schedule:Compact"]["LIGHTS-1"]
    return model


def test_a_model_that_segfaults_energyplus_is_an_error_naming_the_signal(temp_dir,
                                                                         quiet_crash):
    env = plants.make("datacenter-eplus", model=crashing_model(), days=1)
    with pytest.raises(EnergyPlusError) as info:
        env.reset(seed=0)
    message = str(info.value)
    assert ("EnergyPlus's process was killed by signal 11 (SIGSEGV: a crash in compiled code) "
            "before the start") in message
    assert "LIGHTS-1, item not found" in message            # the error file's tail
    assert "output folder is removed" in message
    assert left_behind(temp_dir) == ([], [])
    env.close()


def test_keep_output_keeps_the_folder_of_a_crash_and_says_where(temp_dir, quiet_crash):
    env = plants.make("datacenter-eplus", model=crashing_model(), days=1, keep_output=True)
    with pytest.raises(EnergyPlusError, match="SIGSEGV") as info:
        env.reset(seed=0)
    (kept,), children = left_behind(temp_dir)
    assert f"its output folder is kept: {temp_dir / kept}" in str(info.value)
    assert (temp_dir / kept / "eplusout.err").exists() and children == []


@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL])
def test_energyplus_killed_mid_episode_is_an_error_at_once(temp_dir, quiet_crash, sig):
    env = plants.make("datacenter-eplus", days=1)
    env.reset(seed=0)
    for _ in range(5):
        env.step(HOLD)
    os.kill(env._sim.link.process.pid, sig)
    start = time.monotonic()
    with pytest.raises(EnergyPlusError, match=rf"killed by signal {int(sig)} \({sig.name}[:)].* "
                                              "before zone timestep 6"):
        env.step(HOLD)
    assert time.monotonic() - start < 10                     # no wait for step_timeout
    assert left_behind(temp_dir) == ([], [])
    obs, _ = env.reset(seed=0)                               # the plant itself still works
    assert np.isfinite(obs).all()
    env.close()


def test_energyplus_that_hangs_is_a_timeout_and_is_ended(temp_dir, monkeypatch):
    hang = eplus._EnergyPlusRun._on_zone_timestep

    def hangs_at_step_3(self, state):       # runs in the forked child
        if self.step == 3:
            time.sleep(600)
        hang(self, state)

    monkeypatch.setattr(eplus._EnergyPlusRun, "_on_zone_timestep", hangs_at_step_3)
    env = plants.make("datacenter-eplus", days=1, step_timeout=0.5)
    env.reset(seed=0)
    for _ in range(3):
        env.step(HOLD)
    start = time.monotonic()
    with pytest.raises(TimeoutError, match="did not reach zone timestep 4 within 0.5 s"):
        env.step(HOLD)
    assert time.monotonic() - start < 5
    assert left_behind(temp_dir) == ([], [])


def raise_after(owner, name, exc):
    """A replacement for ``owner.name`` that runs the original, then raises ``exc``."""
    original = getattr(owner, name)

    def raising(*args, **kwargs):
        original(*args, **kwargs)
        raise exc
    return raising


@pytest.mark.parametrize("owner, name", [
    (eplus, "_write_job"),                          # the inputs are written, nothing started
    (child_process.ParentLink, "start"),            # just forked
    (child_process.ParentLink, "receive"),          # EnergyPlus has sized and warmed up
])
@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit])
def test_an_interrupt_during_start_up_leaves_nothing_behind(temp_dir, monkeypatch, owner, name,
                                                            exc):
    monkeypatch.setattr(owner, name, raise_after(owner, name, exc))
    env = plants.make("datacenter-eplus", days=1)
    with pytest.raises(exc):
        env.reset(seed=0)
    assert left_behind(temp_dir) == ([], [])


def test_an_interrupt_mid_episode_leaves_nothing_behind(temp_dir, monkeypatch):
    env = plants.make("datacenter-eplus", days=1)
    env.reset(seed=0)
    env.step(HOLD)
    link = child_process.ParentLink
    monkeypatch.setattr(link, "receive", raise_after(link, "receive", KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        env.step(HOLD)
    assert left_behind(temp_dir) == ([], [])


# The plant's process ends without closing the plant: exits, is stopped by SIGTERM through the
# handler the toolkit command installs (SystemExit), or is killed outright.
ENDINGS = {
    "exits": "sys.exit(0)",
    "SIGTERM as SystemExit": "signal.signal(signal.SIGTERM, lambda *a: sys.exit(143)); "
                             "os.kill(os.getpid(), signal.SIGTERM); time.sleep(30)",
    "SIGKILL": "os.kill(os.getpid(), signal.SIGKILL)",
}


@pytest.mark.parametrize("ending", list(ENDINGS))
def test_no_folder_outlives_the_plants_process(temp_dir, ending):
    script = textwrap.dedent(f"""
        import os, signal, sys, time
        import plants
        env = plants.make("datacenter-eplus", days=1)
        env.reset(seed=0)
        env.step([16.0, 16.0, 7.0, 7.0])
        assert len(os.listdir({str(temp_dir)!r})) == 1
        {ENDINGS[ending]}
        """)
    # The output pipes stay open until the orphaned EnergyPlus process has also ended.
    subprocess.run([sys.executable, "-c", script], env={**os.environ, "TMPDIR": str(temp_dir)},
                   capture_output=True, timeout=120)
    deadline = time.monotonic() + 10
    while os.listdir(temp_dir) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert os.listdir(temp_dir) == []


def write_idf(folder):
    """The official building as an IDF, converted by EnergyPlus (in a child process)."""
    source = folder / "building.epJSON"
    source.write_text(json.dumps(build_official_epjson(engine_version())))
    link = child_process.ParentLink(eplus._convert_idf, (str(source), str(folder)), "EnergyPlus")
    link.start()
    assert link.receive(timeout=60) == b"0"
    link.close()
    source.unlink()
    return folder / "building.idf"


def test_an_idf_is_converted_in_a_child_process_that_may_crash(temp_dir, tmp_path_factory,
                                                               monkeypatch, quiet_crash):
    idf = write_idf(tmp_path_factory.mktemp("idf"))
    model = eplus.load_model_file(idf)
    assert "West Zone" in model["Zone"] and left_behind(temp_dir) == ([], [])

    def segfaults(link, path, work):          # runs in the forked child
        os.kill(os.getpid(), signal.SIGSEGV)

    monkeypatch.setattr(eplus, "_convert_idf", segfaults)
    with pytest.raises(EnergyPlusError, match=r"process was killed by signal 11 \(SIGSEGV: a "
                                              r"crash in compiled code\) while reading "
                                              r".*building.idf"):
        eplus.load_model_file(idf)
    assert left_behind(temp_dir) == ([], [])


def test_the_spawn_start_method_gives_the_same_steps(monkeypatch):
    # Where fork is not the start method (macOS, Windows) the child is spawned.
    forked = plants.make("datacenter-eplus", days=1)
    first = [forked.reset(seed=1)[0]] + [forked.step(HOLD)[0] for _ in range(4)]
    forked.close()
    monkeypatch.setattr(child_process, "START_METHOD", "spawn")
    spawned = plants.make("datacenter-eplus", days=1)
    second = [spawned.reset(seed=1)[0]] + [spawned.step(HOLD)[0] for _ in range(4)]
    spawned.close()
    np.testing.assert_array_equal(first, second)


def test_on_dask_energyplus_needs_non_daemonic_workers_and_says_so():
    import dask
    from dask.distributed import Client, LocalCluster

    def one_day(_):
        env = plants.make("datacenter-eplus", days=1)
        try:
            env.reset(seed=0)
            return env.step(HOLD)[1]
        finally:
            env.close()

    for daemon in (True, False):
        with dask.config.set({"distributed.worker.daemon": daemon}), \
                LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                             dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            future = client.submit(one_day, 0)
            if daemon:
                with pytest.raises(RuntimeError, match="DASK_DISTRIBUTED__WORKER__DAEMON=False"):
                    future.result()
            else:
                assert np.isfinite(future.result())


def _echo_late(link, delay):
    """Child body: answer each message after ``delay`` s, until asked to stop."""
    import time as _time
    while (message := link.receive()) is not None:
        _time.sleep(delay)
        link.send(message + b"!")


@pytest.mark.parametrize("spin, delay", [(1e-3, 0.0), (1e-3, 0.02), (0.0, 0.0)])
def test_the_pipe_answers_whether_the_reply_comes_within_the_polling_or_after(
        monkeypatch, spin, delay):
    """Each side polls the pipe for up to SPIN_S before blocking: a reply inside that window
    and one after it (a controller thinking longer) both arrive, and a timeout still holds."""
    import time as _time
    monkeypatch.setattr(child_process, "SPIN_S", spin)
    link = child_process.ParentLink(_echo_late, (delay,), "echo")
    link.start()
    try:
        for i in range(5):
            link.send(b"m%d" % i)
            assert link.receive(timeout=10) == b"m%d!" % i
        t0 = _time.perf_counter()
        with pytest.raises(TimeoutError):
            link.receive(timeout=0.05)                  # nothing was sent: nothing comes
        assert _time.perf_counter() - t0 < 0.05 + spin + 1.0
    finally:
        link.close()


def test_the_pipes_framing_keeps_messages_whole_apart_and_compatible_with_connection():
    """Back-to-back messages come out one at a time, a message larger than one read comes
    whole, either end may be a plain multiprocessing Connection, and a closed pipe is
    EOFError."""
    ours, theirs = multiprocessing.Pipe()
    channel = child_process._Channel(ours)
    big = bytes(range(256)) * 1200                     # 300 kB: several reads
    theirs.send_bytes(b"first")
    theirs.send_bytes(b"")                             # the stop message is empty
    theirs.send_bytes(b"third")
    assert channel.readable()
    assert [channel.receive() for _ in range(3)] == [b"first", b"", b"third"]
    assert not channel.readable()
    channel.send(b"to a Connection")
    assert theirs.recv_bytes() == b"to a Connection"
    sender = threading.Thread(target=theirs.send_bytes, args=(big,))
    sender.start()
    assert channel.receive() == big
    sender.join()
    received = []
    receiver = threading.Thread(target=lambda: received.append(theirs.recv_bytes()))
    receiver.start()
    channel.send(big)
    receiver.join()
    assert received == [big]
    theirs.close()
    assert channel.readable()                          # a closed pipe reads as readable
    with pytest.raises(EOFError):
        channel.receive()
    ours.close()
