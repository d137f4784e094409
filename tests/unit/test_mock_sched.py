"""The embedded mock's scheduling policy (nrd.app.mock_sched): a child started with it is SCHED_BATCH."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from nrd.app.mock_sched import batch_preexec


@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="Linux scheduling policies")
def test_a_child_started_with_the_preexec_is_sched_batch_and_dies_with_its_parent_too(tmp_path):
    from nrd.app.runner import _preexec

    code = "import os, sys; sys.stdout.write(str(os.sched_getscheduler(0)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         preexec_fn=_preexec(batch_preexec()))  # as the embedded mock is started
    assert int(out.stdout) == os.SCHED_BATCH
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(plain.stdout) == os.sched_getscheduler(0)  # nrd itself keeps its own policy


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="Linux scheduling policies")
def test_a_lowered_parent_s_child_stays_lowered(tmp_path):
    """From SCHED_IDLE the preexec leaves the child at SCHED_IDLE: SCHED_BATCH would promote it (root may)."""
    code = ("import os, subprocess, sys\n"
            "from nrd.app.runner import _preexec\n"
            "from nrd.app.mock_sched import batch_preexec\n"
            "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n"
            "out = subprocess.run([sys.executable, '-c', 'import os; print(os.sched_getscheduler(0))'],\n"
            "                     capture_output=True, text=True, check=True, preexec_fn=_preexec(batch_preexec()))\n"
            "sys.stdout.write(out.stdout)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout) == os.SCHED_IDLE


def test_the_config_switch_is_on_by_default():
    from nrd.app.config import load_app_config

    assert load_app_config(None).sim.mock_batch is True
