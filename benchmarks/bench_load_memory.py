"""What ``load()`` costs in memory and time, and what crafted files cost before they are refused.

Each measurement runs in a fresh interpreter (so its peak resident memory is its own): the peak RSS that ``load()``
adds over the process before it, as a multiple of the bytes of the model's arrays, and the time and added peak RSS
of refusing a zip bomb (a small file whose ``data`` member inflates to 1 GiB), an ``.npy`` whose header declares a
(10^7, 10^7) array, an unexpected 1 GiB member and JSON nested 100,000 deep. Results are printed as a Markdown table
(``docs/benchmarks.md`` and ``docs/reliability.md`` quote them).

    python benchmarks/bench_load_memory.py            # a model with ~0.5 GB of arrays
    python benchmarks/bench_load_memory.py --quick    # ~20 MB of arrays, for CI's smoke test

To measure another commit, run it from that commit's checkout: ``cd <checkout> && PYTHONPATH=. python
<this script>`` (the measuring children import the package of their working folder).
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from pathlib import Path

import numpy as np

# In the child: a small model is loaded first (so the compiled kernels and lazily imported modules are in memory
# before the measurement), then the kernel's peak-RSS mark is reset (/proc/self/clear_refs) and the file loaded.
CHILD = textwrap.dedent(
    """
    import sys, time
    from sb3_ertsq import ERTSQ, DamagedModelFileError

    def status(key):
        for line in open("/proc/self/status"):
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024

    ERTSQ.load(sys.argv[2])
    with open("/proc/self/clear_refs", "w") as handle:
        handle.write("5")
    before = status("VmRSS")
    start = time.perf_counter()
    try:
        model = ERTSQ.load(sys.argv[1])
        outcome = "loaded"
    except DamagedModelFileError as error:
        outcome = "refused: " + str(error)[:120]
    except Exception as error:  # what an older version raised
        outcome = f"failed with {type(error).__name__}: " + str(error)[:120]
    seconds = time.perf_counter() - start
    print(f"{status('VmHWM') - before} {seconds} {outcome}")
    """
)


def measure(path: Path, warm_up: Path) -> tuple[int, float, str]:
    """(peak RSS bytes that load() added, seconds, what happened) in a fresh interpreter, after loading ``warm_up``."""
    command = [sys.executable, "-c", CHILD, str(path), str(warm_up)]
    out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    added, seconds, outcome = out.strip().split(" ", 2)
    return int(added), float(seconds), outcome


def model_file(folder: Path, bins: int, name: str = "model") -> tuple[Path, int]:
    """A saved ERTS-Q model on MazeEnv-v0 on a ``bins`` x ``bins`` grid, its Q-table filled with random values (so
    that its pages are real, not the zeros the OS hands out lazily), and the bytes of all its arrays."""
    from sb3_ertsq import ERTSQ

    model = ERTSQ("MazeEnv-v0", seed=0, bins=[bins, bins]).learn(2000)
    model.q_table[:] = np.random.default_rng(0).random(model.q_table.shape)
    path = folder / f"{name}.zip"
    model.save(path)
    with zipfile.ZipFile(path) as archive:
        array_bytes = sum(info.file_size for info in archive.infolist() if info.filename.endswith(".npy"))
    return path, array_bytes


def crafted_files(folder: Path, valid: Path) -> dict[str, Path]:
    """The crafted files of docs/reliability.md, built from the valid model file."""
    members = {info.filename: zipfile.ZipFile(valid).read(info.filename) for info in zipfile.ZipFile(valid).infolist()}

    def write(name: str, replace: dict[str, bytes]) -> Path:
        path = folder / f"{name}.zip"
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
            for member, content in {**members, **replace}.items():
                archive.writestr(member, content)
        return path

    huge = io.BytesIO()
    np.lib.format.write_array_header_1_0(huge, {"descr": "<f8", "fortran_order": False, "shape": (10**7, 10**7)})
    nested = json.dumps({**json.loads(members["data"]), "x": 0}).replace('"x": 0', '"x": ' + "[" * 10**5 + "]" * 10**5)
    return {
        "data member inflating to 1 GiB (zip bomb)": write("bomb", {"data": b" " * 2**30}),
        "an unexpected member inflating to 1 GiB": write("extra", {"extra.bin": bytes(2**30)}),
        ".npy header declaring (10^7, 10^7) float64": write("header", {"arrays/policy/q_table.npy": huge.getvalue()}),
        "JSON nested 100,000 deep": write("nested", {"data": nested.encode()}),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a small model and one round (CI's smoke test)")
    parser.add_argument("--rounds", type=int, default=3, help="fresh interpreters per measurement (median reported)")
    parser.add_argument("--skip-crafted", action="store_true", help="measure the valid model only")
    args = parser.parse_args()
    rounds = 1 if args.quick else args.rounds
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        valid, array_bytes = model_file(folder, 300 if args.quick else 4000)
        warm_up, _ = model_file(folder, 20, name="warm_up")
        import sb3_ertsq

        print(f"package: {Path(sb3_ertsq.__file__).parent} (the children import the one of their working folder)")
        print(f"model file: {valid.stat().st_size / 1e6:.1f} MB on disk, arrays {array_bytes / 1e6:.1f} MB\n")
        print("| file | outcome | added peak RSS | x arrays | time (ms) |")
        print("|---|---|---|---|---|")
        cases = {"valid ERTS-Q model": valid, **({} if args.quick or args.skip_crafted else crafted_files(folder, warm_up))}
        for what, path in cases.items():
            runs = [measure(path, warm_up) for _ in range(rounds)]
            added = statistics.median(run[0] for run in runs)
            seconds = statistics.median(run[1] for run in runs)
            outcome = runs[0][2].split(":")[0]
            ratio = f"{added / array_bytes:.2f}" if outcome == "loaded" else "-"
            size = f"{path.stat().st_size / 1e6:.2f} MB"
            print(f"| {what} ({size}) | {outcome} | {added / 1e6:.0f} MB | {ratio} | {seconds * 1000:.0f} |")


if __name__ == "__main__":
    main()
