"""The documentation site: it builds with warnings as errors, its links resolve offline, and its examples run.

Every ```python and ```bash block of a page runs, in the page's order, in one folder per page (so a page's
``train`` is there for its ``enjoy``), except the bash lines of ``NOT_RUN`` (each with the test that covers it
instead) and with the budgets of ``SMALLER_BUDGETS``; a ```yaml block headed ``# <name>.yml`` is written to that
file first. The README's examples are held to the same rule. Pseudo-code is fenced as ```text, never as ```python.
"""

from __future__ import annotations

import html.parser
import os
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)
README = ROOT / "README.md"

# Lines of ```bash blocks that this test does not run, by their start, and why.
NOT_RUN = {
    "make test": "the test command CI itself runs",
    "make docs": "test_site_builds_without_warnings builds the site as `make docs` does",
    "pip install": "CI installs the project and its extras from pyproject.toml (`make install`)",
    "python -m build": "CI builds the sdist and the wheel and installs the wheel with each extra (.ci/check_install.sh)",
    "tensorboard --logdir": "a server that runs until stopped; tests/test_tensorboard_server.py starts one on a run folder",
    "python scripts/reproduce_paper.py": "3-6 minutes; its --quick mode runs in tests/test_reproduce_paper.py",
    "python benchmarks/bench_speed.py": "minutes of timing; its --quick mode runs in tests/test_benchmarks.py",
    "python benchmarks/bench_gym_envs.py": "minutes of timing; its --quick mode runs in tests/test_benchmarks.py",
    "sb3-ertsq experiment run experiments/": "minutes to hours of runs; tests/test_engine.py runs small specs through "
    "the same command (records, resume, Ctrl-C, a Dask cluster)",
    "sb3-ertsq experiment report runs/": "tests/test_engine.py reports its runs through the same code",
    "sb3-ertsq experiment report experiments/": "a minute or two per report of the committed records; "
    "tests/test_engine.py reports its runs through the same code",
    "dask scheduler": "a server that runs until stopped; tests/test_engine.py starts one with two workers",
    "dask worker": "as dask scheduler",
    "python benchmarks/bench_toy_text.py": "minutes of timing, and MushroomRL in a venv of its own; its --quick mode runs "
    "in tests/test_benchmarks.py",
    "python scripts/tune_classic_control.py": "12-60 minutes of sweeps; its --quick mode (grid and tile coding) runs in "
    "tests/test_classic_control.py",
}
# Make targets that run as their recipes (read from the Makefile), the installation they depend on being CI's own.
MAKE_RECIPES = ("make train",)
# The same commands with smaller budgets: what they do is unchanged, only how long.
SMALLER_BUDGETS = {
    "--n-trials 20": "--n-trials 2",
    "--n-trials 50": "--n-trials 2",
    "--n-timesteps 100000": "--n-timesteps 20000",
}
FENCE = re.compile(r"^(\s*)```(\w*)\s*$")


def fenced_blocks(path: Path) -> list[tuple[str, str]]:
    """(language, body) of the page's fenced blocks, in order (a fence's info string is its language)."""
    blocks, body, current, indent = [], [], None, ""
    for line in path.read_text(encoding="utf-8").splitlines():
        match = FENCE.match(line)
        if current is None and match and match.group(2):
            current, indent, body = match.group(2), match.group(1), []
        elif current is not None and match and not match.group(2):
            blocks.append((current, "\n".join(body)))
            current = None
        elif current is not None:
            body.append(line[len(indent) :] if line.startswith(indent) else line)
    return blocks


def code_blocks(path: Path, language: str) -> list[str]:
    return [body for lang, body in fenced_blocks(path) if lang == language]


def pages_with(language: str) -> list[Path]:
    return [p for p in [README, *PAGES] if code_blocks(p, language)]


def page_id(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site as `make docs` builds it: -W (warnings are errors), -n (every reference must resolve), from scratch."""
    out = tmp_path_factory.mktemp("site")
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-E", "-q", "-b", "html", str(DOCS), str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f"the site does not build cleanly:\n{result.stdout[-3000:]}\n{result.stderr[-6000:]}"
    return out


def test_site_builds_without_warnings(site: Path) -> None:
    """Every page of docs/ is in the site (none orphaned), with the API reference generated from the docstrings."""
    built = {p.relative_to(site).with_suffix("") for p in site.rglob("*.html")}
    for page in PAGES:
        assert page.relative_to(DOCS).with_suffix("") in built, f"{page_id(page)} is not in the site"
    api = (site / "api.html").read_text(encoding="utf-8")
    for name in (
        "sb3_ertsq.ERTSQ",
        "sb3_ertsq.QLearning",
        "sb3_ertsq.callbacks.LearnerStatsCallback",
        "sb3_ertsq.UniformGrid",
    ):
        assert f'id="{name}"' in api, f"the API reference has no entry for {name}"
    ertsq = (site / "algorithms" / "ertsq.html").read_text(encoding="utf-8")
    assert "exploration_weight" in ertsq and "λ (eq. 13)" in ertsq, "the ERTSQ page lacks its parameter table"
    cli = (site / "cli.html").read_text(encoding="utf-8")
    assert "--n-timesteps" in cli and "--record" in cli, "the command line page lacks the commands' --help"
    quickstart = (site / "quickstart.html").read_text(encoding="utf-8")
    assert "maze_agent.gif" in quickstart and (site / "_images" / "maze_agent.gif").is_file(), "the README's GIF"


def test_the_site_loads_nothing_from_the_network(site: Path) -> None:
    """Every script and stylesheet of every page (MathJax included) is a file of the site: it renders offline."""
    remote = []
    for page in site.rglob("*.html"):
        text = page.read_text(encoding="utf-8")
        remote += [
            f"{page.relative_to(site)}: {url}"
            for url in re.findall(r'<(?:script|link)[^>]+(?:src|href)="(https?://[^"]+)"', text)
        ]
    assert not remote, "loaded from the network:\n" + "\n".join(remote[:10])
    math = (site / "algorithms" / "ertsq.html").read_text(encoding="utf-8")
    assert re.search(r'<script[^>]+src="[^"]*mathjax[^"]*"', math, re.I), "the equations' MathJax is not on the page"


class _Links(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if value is None:
                continue
            if name == "id":
                self.ids.add(value)
            elif (tag == "a" and name == "href") or (tag in ("img", "script") and name == "src"):
                self.links.append(value)
            elif tag == "link" and name == "href":
                self.links.append(value)


def _parse(path: Path) -> _Links:
    parser = _Links()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def test_every_link_of_the_site_resolves_offline(site: Path) -> None:
    """Each relative link and image of every built page names a file of the site, and its #anchor an id there;
    external links are well-formed http(s) or mailto URLs (reaching them would need a network)."""
    parsed = {p: _parse(p) for p in site.rglob("*.html")}
    broken = []
    n_checked = 0
    for page, links in parsed.items():
        for link in links.links:
            url = urlparse(link)
            if url.scheme in ("http", "https"):
                if not url.netloc:
                    broken.append(f"{page.relative_to(site)}: malformed URL {link}")
                continue
            if url.scheme in ("mailto", "data"):
                continue
            assert not url.scheme, f"{page.relative_to(site)}: unexpected link scheme in {link}"
            target = (page.parent / unquote(url.path)).resolve() if url.path else page
            n_checked += 1
            if not target.exists():
                broken.append(f"{page.relative_to(site)}: {link} -> no such file")
            elif url.fragment and target.suffix == ".html":
                ids = parsed[target].ids if target in parsed else _parse(target).ids
                if unquote(url.fragment) not in ids:
                    broken.append(f"{page.relative_to(site)}: {link} -> no anchor #{url.fragment}")
    assert n_checked > 200, f"only {n_checked} internal links found: the check is not looking at the site"
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_readme_links_resolve() -> None:
    """The README's relative links (read on the repository's front page) name files that exist."""
    links = re.findall(r"\]\(([^)\s]+)\)", README.read_text(encoding="utf-8"))
    relative = [link for link in links if not urlparse(link).scheme]
    assert relative, "the README has no relative links: the pattern is not finding them"
    missing = [link for link in relative if not (ROOT / unquote(link.split("#")[0])).exists()]
    assert not missing, f"README links to missing files: {missing}"


def _example_env() -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("DISPLAY", None)  # `enjoy` renders to frames, never to a window
    return env


def make_recipe(target: str) -> list[str]:
    """The commands of a Makefile target's recipe, ``$(BIN)`` being the virtual environment's bin folder."""
    lines = (ROOT / "Makefile").read_text(encoding="utf-8").splitlines()
    start = next(k for k, line in enumerate(lines) if re.match(rf"{target}\s*:", line))
    recipe = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        recipe.append(line.strip().replace("$(BIN)", ".venv/bin"))
    assert recipe, f"the Makefile's {target} has no recipe"
    return recipe


def runnable_script(blocks: list[str]) -> tuple[str, list[str]]:
    """The blocks as one bash script: NOT_RUN lines left out (returned), MAKE_RECIPES expanded, SMALLER_BUDGETS applied."""
    lines, skipped = ["set -euo pipefail"], []
    for block in blocks:
        for line in block.splitlines():
            command = line.strip()
            if command in MAKE_RECIPES:
                lines.extend(make_recipe(command.removeprefix("make ")))
                continue
            if any(command.startswith(prefix) for prefix in NOT_RUN):
                skipped.append(command)
                continue
            for large, small in SMALLER_BUDGETS.items():
                line = line.replace(large, small)
            lines.append(line)
    return "\n".join(lines) + "\n", skipped


def test_not_run_lines_are_all_still_in_the_docs() -> None:
    """Every NOT_RUN entry matches a documented line (a stale exception would hide nothing, but lie)."""
    skipped = [line for page in pages_with("bash") for line in runnable_script(code_blocks(page, "bash"))[1]]
    for prefix in NOT_RUN:
        assert any(line.startswith(prefix) for line in skipped), f"NOT_RUN has {prefix!r}, which no page shows"


def example_steps(page: Path) -> list[tuple[str, str]]:
    """The page's examples as steps in the page's order: ("python", script) for each run of consecutive python blocks,
    ("bash", script) for each bash block, ("file", name + body) for each YAML block headed ``# <name>.yml``."""
    steps: list[tuple[str, str]] = []
    for language, body in fenced_blocks(page):
        if language == "python" and steps and steps[-1][0] == "python":
            steps[-1] = ("python", steps[-1][1] + "\n\n" + body)
        elif language == "python":
            steps.append(("python", body))
        elif language == "bash":
            steps.append(("bash", runnable_script([body])[0]))
        elif language == "yaml" and re.match(r"# [\w.-]+\.ya?ml\n", body + "\n"):
            steps.append(("file", body))
    return steps


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    "page", [p for p in [README, *PAGES] if code_blocks(p, "python") or code_blocks(p, "bash")], ids=page_id
)
def test_examples_run(page: Path, tmp_path: Path) -> None:
    """The page's python and bash blocks run in the page's order, in one folder that holds only the repository's
    scripts, benchmarks, notebooks and virtual environment (consecutive python blocks as one script; YAML files it
    names written first)."""
    for folder in ("scripts", "benchmarks", "notebooks"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    (tmp_path / ".venv").symlink_to(Path(sys.executable).parent.parent)  # the README's `.venv/bin/sb3-ertsq ...`
    (tmp_path / "docs" / "img").mkdir(parents=True)
    for k, (kind, text) in enumerate(example_steps(page)):
        if kind == "file":
            name = text.splitlines()[0].removeprefix("# ").strip()
            (tmp_path / name).write_text(text + "\n", encoding="utf-8")
            continue
        script = tmp_path / f"step{k}.{'py' if kind == 'python' else 'sh'}"
        script.write_text(text, encoding="utf-8")
        command = [sys.executable if kind == "python" else "bash", script.name]
        result = subprocess.run(command, cwd=tmp_path, env=_example_env(), capture_output=True, text=True, timeout=880)
        assert result.returncode == 0, (
            f"{page_id(page)}: example {k} ({kind}) fails:\n{text}\n{result.stdout[-3000:]}\n{result.stderr[-4000:]}"
        )


# The flags of the documented commands that name what they write, and the files each writes there.
OUTPUT_FLAGS = {
    "--save-path": (".zip", ".config.yml", ".checkpoint.zip"),
    "-o": ("",),
    "--out": ("",),
    "--record": ("",),
    "--output-dir": ("/study.log", "/trials.csv"),
    "--tensorboard-log": ("/run_1/events.out",),
}


def shell_lines(markdown: str) -> list[str]:
    """The lines of a page's shell code blocks (```bash, ```sh, ```console or unlabelled), fence by fence."""
    lines, language = [], None
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            language = line.strip()[3:].strip() if language is None else None
            continue
        if language in ("bash", "sh", "console", ""):
            lines.append(line)
    return lines


def documented_outputs() -> set[str]:
    """The files that the commands of the README and the docs write in the working folder (paths as given)."""
    outputs = set()
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        for line in shell_lines(page.read_text()):
            words = line.split()
            if not words or not re.search(r"sb3-ertsq$|^python$", words[0].rsplit("/", 1)[-1]):
                continue
            for flag, suffixes in OUTPUT_FLAGS.items():
                for k, word in enumerate(words[:-1]):
                    if word == flag and not words[k + 1].startswith("-"):
                        outputs.update(words[k + 1].rstrip("/") + suffix for suffix in suffixes)
            if words[1:2] == ["train"] and "--save-path" not in words and "sb3-ertsq" in words[0]:
                outputs.add("models/run/model.zip")  # train's default save path
    return {path for path in outputs if not path.startswith(("/", "$", "<"))}


def test_what_the_documented_commands_write_is_ignored_by_git() -> None:
    """Running the README's or the docs' commands in a checkout leaves nothing for ``git status`` to show."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split())
    # the docs' own pictures and the experiments' records are regenerated on purpose, and committed
    outputs = {o for o in documented_outputs() - tracked if not any(t.startswith(o.rstrip("/") + "/") for t in tracked)}
    assert {"runs/ertsq_maze.zip", "maze.gif", "curves.png", "tree.png", "sweeps/study.log"} <= outputs
    result = subprocess.run(["git", "check-ignore", "--no-index", "--verbose", "--non-matching", *sorted(outputs)],
                            cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    not_ignored = [line.split("\t")[-1] for line in result.stdout.splitlines() if line.startswith("::")]
    assert not not_ignored, f"written by documented commands but not in .gitignore: {not_ignored}"
