"""Sphinx configuration of the documentation site (``make docs``; built with warnings as errors by tests/test_docs.py).

The pages are the Markdown files of ``docs/`` (MyST), so the site and the files read on GitHub are the same text;
the API reference comes from the docstrings (autodoc, SB3's ``:param x:`` style).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The package is imported as installed (`pip install -e .`), the same layout as the checkout.
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

from sb3_ertsq.version import __version__  # noqa: E402

project = "sb3_ertsq"
author = "the sb3_ertsq developers"
copyright = "2026, the sb3_ertsq developers"
release = __version__
version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    # MathJax shipped with the site (not loaded from a CDN): the equations render offline
    "sphinx-mathjax-offline",  # (the module name of the sphinx-mathjax-offline package)
    "sphinx.ext.viewcode",
    "sb3_ertsq_docs",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "img/*.md"]
# study.json, results.json and the like are data the pages are rendered from, not pages.
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
# "#the-librarys-defaults"-style anchors, as GitHub makes them, so one link works on GitHub and in the site.
myst_heading_anchors = 4

# Every reference must resolve: a missing page, anchor or API name is a warning, and the build runs with -W.
nitpicky = True
nitpick_ignore_regex = [
    # Python's, numpy's, gymnasium's, torch's and SB3's own names: their inventories need a network.
    (r"py:.*", r"(numpy|np|gym|gymnasium|spaces|th|torch|stable_baselines3|optuna|numba|nb|structref)(\..*)?"),
    (r"py:.*", r"(pathlib|io|collections|typing|multiprocessing|argparse|dataclasses|abc)\..*"),
    (r"py:.*", r"(Path|Module|BaseCallback|CallbackList|BaseAlgorithm|BasePolicy|VecEnv|GymEnv|Schedule|MaybeCallback)"),
    # our type aliases, and typing variables of the `Self` pattern
    (r"py:.*", r"(Bounds|VectorEnv|(sb3_ertsq\.[\w.]+\.)?Self\w+)"),
    # internal bases and handles that show-inheritance and signatures name (the kernels' plumbing, not API)
    (
        r"py:class",
        r"sb3_ertsq\.(vec_env\.transitions\.TransitionSource|models\.component\.ModelComponent"
        r"|vec_env\.gym_vec_env\._GymTransitions|planning\.process\.planner\.PlannerProcess)",
    ),
    # gymnasium's Env attributes named in the docstrings envs inherit
    (r"py:attr", r"(observation_space|action_space|np_random_seed|np_random|render_mode|metadata|spec)"),
]

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_default_options = {"show-inheritance": True}
autodoc_preserve_defaults = True

# The site must build without a network: no inventories are fetched (intersphinx_mapping stays empty).
intersphinx_mapping: dict[str, tuple[str, str | None]] = {}

html_theme = "sphinx_rtd_theme"
html_title = f"sb3_ertsq {__version__}"
html_static_path: list[str] = []
