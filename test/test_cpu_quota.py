"""CpuQuota: the companion computer's CPU budget as a cgroup (uam_sim.bringup.cpu_quota)."""

import os
import subprocess
import time

import pytest
from uam_sim.bringup.cpu_quota import (CpuQuota, CpuQuotaError, PERIOD_US, RESERVE_SHARES_V1,
                                       V1_CPU)


def _fake_v1(tmp_path):
    cpu, acct = tmp_path / 'cpu', tmp_path / 'cpuacct'
    for root in (cpu, acct):
        root.mkdir()
        (root / 'cgroup.procs').write_text('')
    return cpu, acct


def test_v1_files_are_written_and_removed(tmp_path):
    """A quarter of a core is 25000 of 100000 us; members go to both hierarchies."""
    cpu, acct = _fake_v1(tmp_path)
    quota = CpuQuota(0.25, name='g1', v2_root=None, v1_cpu=cpu, v1_cpuacct=acct)
    assert quota.version == 1
    assert (cpu / 'g1' / 'cpu.cfs_quota_us').read_text() == '25000'
    assert (cpu / 'g1' / 'cpu.cfs_period_us').read_text() == str(PERIOD_US)
    assert (cpu / 'g1' / 'cpu.shares').read_text() == str(RESERVE_SHARES_V1)   # reserved
    quota.add(4242)
    assert (cpu / 'g1' / 'cgroup.procs').read_text() == '4242'
    assert (acct / 'g1' / 'cgroup.procs').read_text() == '4242'
    assert '0.25 of one core' in quota.describe()
    for path in list((cpu / 'g1').iterdir()) + list((acct / 'g1').iterdir()):
        path.unlink()       # a fake tree keeps its files; the kernel's would vanish
    quota.close()
    assert not (cpu / 'g1').exists() and not (acct / 'g1').exists()


@pytest.mark.parametrize('fraction', [0.0, -0.5, float('nan'), 1e6])
def test_a_bad_fraction_is_refused(fraction, tmp_path):
    """The budget is a fraction of one core in (0, number of CPUs]."""
    with pytest.raises(CpuQuotaError, match='fraction of one core'):
        CpuQuota(fraction, v1_cpu=tmp_path, v1_cpuacct=tmp_path)


def test_no_writable_controller_says_what_was_tried(tmp_path):
    """Neither hierarchy writable: a clear message, nothing left behind."""
    missing = tmp_path / 'no_cgroup_here' / 'cpu'
    with pytest.raises(CpuQuotaError, match=r'cannot cap the CPU: .*cgroup v1 at .*no_cgroup'):
        CpuQuota(0.5, name='g2', v2_root=None, v1_cpu=missing, v1_cpuacct=missing)
    assert not missing.exists()


@pytest.mark.skipif(not os.access(V1_CPU, os.W_OK) or os.geteuid() != 0,
                    reason='needs root and a writable cgroup v1 cpu hierarchy')
def test_the_kernel_caps_a_busy_loop():
    """A busy loop in a 20 % budget uses at most that share of the elapsed time."""
    with CpuQuota(0.2, name=f'uam_test_{os.getpid()}') as quota:
        proc = subprocess.Popen(['sh', '-c', 'while :; do :; done'],
                                preexec_fn=quota.join_self)
        try:
            t0, u0 = time.monotonic(), quota.usage().cpu_s
            while time.monotonic() - t0 < 1.5:
                time.sleep(0.1)
            used, elapsed = quota.usage().cpu_s - u0, time.monotonic() - t0
            assert proc.pid in quota.pids()
        finally:
            proc.kill()
            proc.wait()
    assert 0.0 < used <= 0.2 * elapsed * 1.15 + 0.03, (used, elapsed)


def test_without_reserve_the_weight_is_left_alone(tmp_path):
    cpu, acct = _fake_v1(tmp_path)
    CpuQuota(0.25, name='g3', v2_root=None, v1_cpu=cpu, v1_cpuacct=acct, reserve=False)
    assert not (cpu / 'g3' / 'cpu.shares').exists()
