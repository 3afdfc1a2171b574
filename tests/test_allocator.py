"""The allocator around a rollout (toolkit.allocator): freed memory kept where dask returns it.

The measuring runs in fresh processes: glibc reads ``MALLOC_TRIM_THRESHOLD_`` at start-up.
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest

from toolkit.allocator import _mallopt, memory_kept

GLIBC = _mallopt() is not None

# Page faults of allocating, touching and freeing a 1 MiB array 100 times, outside memory_kept,
# inside it, and outside it again; then the same inside a rollout whose controller does it.
_PROBE = textwrap.dedent("""
    import json, resource
    import numpy as np
    import toolkit
    from toolkit.allocator import memory_kept

    def faults_of_churn():
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(100):
            np.ones(1 << 18, dtype=np.float32)          # 1 MiB, touched, then freed
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    out = {"outside": faults_of_churn()}
    with memory_kept() as changed:
        out["changed"] = changed
        faults_of_churn()                               # the heap grows once
        out["inside"] = faults_of_churn()
    out["after"] = faults_of_churn()

    class Churn:
        name = "churn"
        def reset(self, spec, model, seed):
            self.spec, self.faults = spec, []
        def act(self, obs, info):
            self.faults.append(faults_of_churn())
            return self.spec.nominal_action
        def observe(self, transition):
            pass

    ctrl = Churn()
    toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=0.1))
    out["in_rollout"] = sorted(ctrl.faults)[len(ctrl.faults) // 2]
    print(json.dumps(out))
""")


def _probe(trim):
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    if trim is not None:
        env["MALLOC_TRIM_THRESHOLD_"] = trim
    done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not GLIBC, reason="the C library is not glibc: nothing to tune")
def test_a_rollout_keeps_freed_memory_where_daskss_trim_threshold_returns_it():
    out = _probe("65536")                               # what dask's nanny sets
    # 256 pages a MiB: every churn faults its pages in afresh outside memory_kept ...
    assert out["outside"] > 100 * 200 and out["after"] > 100 * 200
    # ... and not inside it, nor inside a rollout; after the block the worker's setting is back
    assert out["changed"] is True
    assert out["inside"] < 100 and out["in_rollout"] < 100


@pytest.mark.skipif(not GLIBC, reason="the C library is not glibc: nothing to tune")
def test_without_the_variable_nothing_changes():
    out = _probe(None)
    assert out["changed"] is False
    assert out["outside"] < 100 * 200                   # glibc's own dynamic threshold


def test_memory_kept_reads_the_given_environment_and_skips_a_bad_value():
    with memory_kept({}) as changed:
        assert changed is False
    with memory_kept({"MALLOC_TRIM_THRESHOLD_": "not a number"}) as changed:
        assert changed is False
    with memory_kept({"MALLOC_TRIM_THRESHOLD_": "65536"}) as changed:
        assert changed is GLIBC
