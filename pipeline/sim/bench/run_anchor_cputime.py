"""Runs the reference benchmark (../shared/anchors/bench_pybullet_grasp.py) unchanged, except:
(1) it does not wait for a quiet machine (a shared 2-core machine with builds running never is),
(2) its timers read the process's CPU time (time.process_time) instead of wall time, so each
rate is per CPU-second of the benchmark process itself; grasp-sim's `bench` reports the same
kind of figure (`one_core_per_cpu_s`, from the thread's schedstat).

    /tmp/anchorvenv/bin/python run_anchor_cputime.py --runs 5 --scenes 10 --renders 10 \
        --max-foreign 100000 --max-retries 0 --shapes cylinder,mesh --out /tmp/anchor_pybullet.json

The `_2proc` figures and the foreign-CPU columns are not meaningful in this mode.
"""
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.environ.get("GRASP_ANCHORS", os.path.join(HERE, "../../../../shared/anchors")))
import anchor_common  # noqa: E402
import bench_pybullet_grasp as b  # noqa: E402

b.wait_for_quiet = lambda *a, **k: None
anchor_common.wait_for_quiet = b.wait_for_quiet
time.perf_counter = time.process_time
sys.argv = ["bench_pybullet_grasp.py"] + sys.argv[1:]
b.main()
