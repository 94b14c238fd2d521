"""Concurrent SITL runs on one machine never share a port block or a PX4 instance number.

A probe (bind a port, try PX4's lock) is not a reservation: two runs probing at
the same moment both see the same block free. The fleet therefore holds a
claim file per block and per PX4 number for its life. Checked here with a second
process holding claims, as a concurrent run would.
"""
import subprocess
import sys
import textwrap

import pytest

import fwformation.backends.sitl as sitl

HOLDER = textwrap.dedent("""
    import sys
    from pathlib import Path
    import fwformation.backends.sitl as sitl
    sitl.CLAIM_DIR = Path(sys.argv[1])
    base = sitl._claim_block(tcp=(0,), udp=(1,))
    n, _ = sitl.claim_px4_instance(0, set())
    print(base, n, flush=True)
    sys.stdin.read()  # hold the claims until the parent closes our stdin
""")


@pytest.fixture
def claim_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(sitl, "CLAIM_DIR", tmp_path)
    return tmp_path


def test_a_second_process_gets_other_ports_and_another_px4_number_then_the_first_ones_back(claim_dir):
    child = subprocess.Popen([sys.executable, "-c", HOLDER, str(claim_dir)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        held_base, held_n = map(int, child.stdout.readline().split())
        base = sitl._claim_block(tcp=(0,), udp=(1,))
        n, fd = sitl.claim_px4_instance(0, set())
        assert base != held_base and n != held_n
        assert held_n == 0 and n == 1  # the lowest free number each, in the order they were claimed
    finally:
        child.stdin.close()
        child.wait(10)
    sitl._release_block(base)
    import os
    os.close(fd)
    # the holder is gone (its locks with it): its block and number are free again
    again = sitl._claim_block(tcp=(0,), udp=(1,))
    n_again, fd_again = sitl.claim_px4_instance(0, set())
    try:
        assert again == min(held_base, base) and n_again == 0
    finally:
        sitl._release_block(again)
        os.close(fd_again)


def test_a_running_px4_instance_is_skipped_and_a_full_range_is_an_error(claim_dir):
    import fcntl
    import os
    fds = []
    try:
        for k in range(3):  # instances 0..2 "running": PX4 holds its own px4_lock-N
            fd = os.open(claim_dir / f"px4_lock-{k}", os.O_RDWR | os.O_CREAT)
            fcntl.flock(fd, fcntl.LOCK_EX)
            fds.append(fd)
        n, fd = sitl.claim_px4_instance(0, set())
        assert n == 3
        os.close(fd)
        n, fd = sitl.claim_px4_instance(0, {3})  # taken by this fleet already
        assert n == 4
        os.close(fd)
        with pytest.raises(LookupError, match="no free PX4 instance"):
            sitl.claim_px4_instance(0, set(range(3, 100)))
    finally:
        for fd in fds:
            os.close(fd)


def test_a_block_claimed_in_this_process_is_not_given_twice(claim_dir):
    a = sitl._claim_block(tcp=(0,), udp=(1,))
    b = sitl._claim_block(tcp=(0,), udp=(1,))
    try:
        assert a != b
    finally:
        sitl._release_block(a)
        sitl._release_block(b)
    assert sitl._claim_block(tcp=(0,), udp=(1,)) == min(a, b)
    sitl._release_block(min(a, b))
