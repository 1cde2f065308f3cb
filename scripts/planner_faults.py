"""Fault injection for the planner process: kill or stop it at random moments, and see what the learner does.

For each mode (lockstep, async) and each fault (SIGKILL, SIGSTOP), ``--trials`` times: a fresh ERTS-Q learner on
the maze starts ``learn()``, a timer thread sends the signal to the planner process after a random delay, and the
learner must raise a clear error (PlannerError naming the death, PlannerTimeoutError naming the deadline). Each trial
runs in its own learner process under a hard deadline, so a hang is counted, not waited for. Reported per mode and
fault: clear errors, detection time (median / max, from the signal to the error), hangs, leaked processes (the
planner still alive after the learner returned) and leaked ``/dev/shm`` entries; a saved-and-reloaded model after
each fault shows the model stayed usable.

    python scripts/planner_faults.py                      # 20 trials per mode and fault, docs/planner.md
    python scripts/planner_faults.py --trials 2 --output -  # quick
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from sb3_ertsq.experiment.provenance import machine
from sb3_ertsq.experiment.report import update_section

ROOT = Path(__file__).resolve().parents[1]
TRIAL = textwrap.dedent(
    """
    import json, os, random, signal, sys, threading, time
    from sb3_ertsq import ERTSQ
    from sb3_ertsq.planning.process.protocol import PlannerError

    mode, sig, seed, folder = sys.argv[1], getattr(signal, sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    if __name__ == "__main__":
        model = ERTSQ("MazeEnv-v0", seed=seed, planning_steps=15, planner=mode, planner_timeout=2.0)
        model.learn(1000)  # the planner is up and its kernels are loaded
        pid = model.planner_process.pid
        delay = random.Random(seed).uniform(0.0, 1.0)
        sent = []
        def fire():
            os.kill(pid, sig)
            sent.append(time.monotonic())
        threading.Timer(delay, fire).start()
        result = {"pid": pid, "delay": delay}
        try:
            model.learn(10**9, reset_num_timesteps=False)
            result["error"] = None
        except PlannerError as error:
            result["error"] = type(error).__name__
            result["message"] = str(error).splitlines()[0]
            result["detection_s"] = time.monotonic() - sent[0] if sent else None
        if sig == signal.SIGSTOP:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        result["planner_alive_after"] = model.planner_process is not None
        path = os.path.join(folder, "after.zip")
        model.save(path)
        again = ERTSQ.load(path, env="MazeEnv-v0", planner="inline")
        again.learn(500)
        result["usable_after"] = True
        print(json.dumps(result), flush=True)
    """
)


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def run_trial(mode: str, signal_name: str, seed: int, deadline: float) -> dict:
    shm_before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    with tempfile.TemporaryDirectory() as folder:
        script = Path(folder) / "trial.py"
        script.write_text(TRIAL)
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        try:
            done = subprocess.run(
                [sys.executable, str(script), mode, signal_name, str(seed), folder],
                capture_output=True,
                text=True,
                timeout=deadline,
                env=env,
            )
        except subprocess.TimeoutExpired:
            return {"hang": True}
        lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
        if done.returncode != 0 or not lines:
            return {"hang": False, "crash": done.stderr[-2000:]}
        result = json.loads(lines[-1])
    time.sleep(0.2)
    result["hang"] = False
    result["leaked_process"] = alive(result["pid"])
    shm_after = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    result["leaked_segments"] = len(shm_after - shm_before)
    return result


def summary(results: list[dict]) -> dict:
    times = [r["detection_s"] for r in results if r.get("detection_s") is not None]
    return {
        "trials": len(results),
        "clear_errors": sum(1 for r in results if r.get("error")),
        "detection_median_s": statistics.median(times) if times else float("nan"),
        "detection_max_s": max(times) if times else float("nan"),
        "hangs": sum(1 for r in results if r.get("hang")),
        "crashes": sum(1 for r in results if r.get("crash")),
        "leaked_processes": sum(1 for r in results if r.get("leaked_process")),
        "leaked_segments": sum(r.get("leaked_segments", 0) for r in results),
        "usable_after": sum(1 for r in results if r.get("usable_after")),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=20, help="trials per mode and fault (default 20)")
    parser.add_argument("--deadline", type=float, default=90.0, help="seconds before a trial counts as a hang")
    parser.add_argument("--output", default=str(ROOT / "docs" / "planner.md"), help="report file, or - for stdout")
    parser.add_argument(
        "--no-shm-check",
        action="store_true",
        help="report new /dev/shm entries but do not fail on them (other processes running beside the trials, e.g. "
        "parallel tests, create their own; the planner's memory is a memfd that never appears there)",
    )
    args = parser.parse_args(argv)
    rows = []
    for mode in ("lockstep", "async"):
        for signal_name in ("SIGKILL", "SIGSTOP"):
            results = [run_trial(mode, signal_name, seed, args.deadline) for seed in range(args.trials)]
            for r in results:
                if r.get("crash"):
                    print(f"{mode} {signal_name}: a trial crashed:\n{r['crash']}", file=sys.stderr)
            rows.append((mode, signal_name, summary(results)))
            print(mode, signal_name, json.dumps(rows[-1][2]), flush=True)
    info = machine()
    table = [
        "| mode | fault | trials | clear errors | detection median / max | hangs | crashes | leaked processes | "
        "leaked /dev/shm entries | model saved, reloaded, trained after |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for mode, signal_name, s in rows:
        table.append(
            f"| {mode} | {signal_name} | {s['trials']} | {s['clear_errors']} | {s['detection_median_s']:.3f} s / "
            f"{s['detection_max_s']:.3f} s | {s['hangs']} | {s['crashes']} | {s['leaked_processes']} | "
            f"{s['leaked_segments']} | {s['usable_after']} |"
        )
    text = "\n".join(
        [
            f"`python scripts/planner_faults.py --trials {args.trials}` on {info['cpu']} ({info['usable_cores']} "
            f"usable cores), commit {info['commit']}, {info['date']}. The signal goes "
            "to the planner after a random delay of 0-1 s into `learn()`; SIGSTOP trials use `planner_timeout=2.0`, "
            "so their detection time is that deadline plus the wait's last check.",
            "",
            *table,
        ]
    )
    if args.output == "-":
        print(text)
    else:
        update_section(Path(args.output), "fault-injection", "## Fault injection\n\n" + text, "The planner process")
    failed = any(
        s["hangs"] or s["crashes"] or s["leaked_processes"] or (s["leaked_segments"] and not args.no_shm_check)
        for *_, s in rows
    )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
