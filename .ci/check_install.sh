#!/usr/bin/env bash
# Build the sdist and the wheel as a release would (python -m build: the wheel is built from the sdist), then install
# the wheel, alone and with each extra, into fresh virtual environments with no checkout on the path, and run a
# command of each: what a user gets from `pip install sb3_ertsq[extra]` works with nothing else.
#
#   bash .ci/check_install.sh [python]       (default: .venv/bin/python, which has `build`; TORCH_SPEC as in make)
set -euo pipefail
# nothing of a checkout on the path: the venvs must find the package in the wheel they installed
unset PYTHONPATH
cd "$(dirname "$0")/.."
ROOT=$(pwd)
PYTHON=${1:-.venv/bin/python}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

"$PYTHON" -m build --outdir "$WORK/dist" . >"$WORK/build.log" 2>&1 || { tail -40 "$WORK/build.log"; exit 1; }
WHEEL=$(ls "$WORK"/dist/sb3_ertsq-*.whl)
SDIST=$(ls "$WORK"/dist/sb3_ertsq-*.tar.gz)
echo "built $(basename "$WHEEL") and $(basename "$SDIST")"
# The sdist holds what the wheel is built from: the package with its hyperparameter files and envs.
tar -tzf "$SDIST" >"$WORK/sdist.txt"
grep -q "sb3_ertsq/hyperparams/ertsq.yml" "$WORK/sdist.txt" && grep -q "sb3_ertsq/envs/maze.py" "$WORK/sdist.txt"

venv_with() {  # a fresh virtual environment with the wheel and the given extra installed; prints its bin folder
    local extra=$1 venv="$WORK/venv-${1:-base}"
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q "$TORCH_SPEC" >"$venv.log" 2>&1
    "$venv/bin/pip" install -q "$WHEEL${extra:+[$extra]}" >>"$venv.log" 2>&1 || { tail -20 "$venv.log" >&2; exit 1; }
    echo "$venv/bin"
}

run_in() {  # run a command in a fresh folder outside the checkout, saying what it checks
    local what=$1
    shift
    local folder
    folder=$(mktemp -d -p "$WORK")
    echo "- $what"
    (cd "$folder" && "$@" >"$folder.log" 2>&1) || { echo "FAILED: $*"; tail -30 "$folder.log"; exit 1; }
}

echo "== the wheel alone"
BIN=$(venv_with "")
run_in "every module imports (but sb3_ertsq.zoo, the zoo extra's), from the installed wheel" "$BIN/python" -c "
import importlib, pkgutil, sb3_ertsq
assert '$ROOT' not in sb3_ertsq.__file__, sb3_ertsq.__file__
names = [m.name for m in pkgutil.walk_packages(sb3_ertsq.__path__, 'sb3_ertsq.') if not m.name.startswith('sb3_ertsq.zoo')]
for name in names:
    if not name.endswith('__main__'):
        importlib.import_module(name)
print(len(names), 'modules')"
run_in "sb3-ertsq train, 3,000 steps of ERTS-Q on the maze" "$BIN/sb3-ertsq" train --algo ertsq --env MazeEnv-v0 \
    --total-timesteps 3000 --no-progress-bar --save-path model
run_in "sb3-ertsq compile" "$BIN/sb3-ertsq" compile

echo "== [sweeps]"
BIN=$(venv_with sweeps)
run_in "sb3-ertsq sweep, two trials on a journal file" "$BIN/sb3-ertsq" sweep --algo qlearning --env MazeEnv-v0 \
    --n-trials 2 --n-timesteps 2000 --n-evaluations 1

echo "== [zoo]"
BIN=$(venv_with zoo)
run_in "rl-zoo3's train, enjoy, plot_train and all_plots" bash -c "
'$BIN/python' -m sb3_ertsq.zoo train --algo qlearning --env MazeEnv-v0 -n 2000 -f logs --eval-freq -1 --seed 0 &&
'$BIN/python' -m sb3_ertsq.zoo enjoy --algo qlearning --env MazeEnv-v0 -f logs --no-render -n 100 &&
'$BIN/python' -m sb3_ertsq.zoo plot_train --help && '$BIN/python' -m sb3_ertsq.zoo all_plots --help"

echo "== [docs]"
BIN=$(venv_with docs)
run_in "the documentation site builds (warnings are errors)" "$BIN/python" -m sphinx -W --keep-going -n -E -q -b html \
    "$ROOT/docs" site
echo "every extra installs from the wheel and works"
