"""Sphinx configuration of the documentation site (make docs).

The pages are Markdown (MyST), the API reference is generated from the docstrings (autodoc);
the build runs with warnings as errors and nitpicky cross-references (make docs, and
tests/test_docs.py), so a broken link or a cross-reference to nothing fails it.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from acms_fmu import __version__  # noqa: E402  (the one version source)

project = "acms-fmu"
author = "acms-fmu contributors"
copyright = "acms-fmu contributors, MIT licence"
version = release = __version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.intersphinx"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "results/**/summary.md", "results/summary.md"]
myst_heading_anchors = 4
myst_enable_extensions = ["dollarmath", "colon_fence"]
# links to files of the repository outside docs/ (code, examples) are plain paths: not documents
suppress_warnings = ["myst.header"]

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "description"
autodoc_preserve_defaults = True
# no network at build time: intersphinx inventories are not fetched (references to Python,
# numpy and the like resolve as plain text, see nitpick_ignore_regex)
intersphinx_mapping = {}

nitpicky = True
# what the docstrings may name without a page here: the standard library, numpy, the
# third-party packages, and type-hint spellings (numpy.typing, builtins)
nitpick_ignore_regex = [
    (r"py:.*", r"(np|numpy|npt|scipy|fmpy|pythonfmu|dask|distributed|pyarrow|pymavlink|numba|matplotlib)(\..*)?"),
    (
        r"py:.*",
        r"(typing|collections|pathlib|os|io|threading|subprocess|argparse|dataclasses|enum|copy|"
        r"signal|socket|zipfile|json|abc|types|concurrent|contextlib|functools|tomllib|ctypes)(\..*)?",
    ),
    (
        r"py:class",
        r"(Path|Callable|Iterable|Iterator|Sequence|Mapping|Any|Self|NDArray|ArrayLike|IntEnum|"
        r"Enum|Protocol|TextIO|BinaryIO|Generator|Hashable|optional|callable|array|ndarray|"
        r"array-like|sequence|mapping|iterable|default|float|int|str|bool|dict|list|tuple|"
        r"type|object|bytes|None)",
    ),
    # the trajectories' private base class, named by the public classes' signatures
    (r"py:class", r"acms_fmu\.control\.trajectories\._Trajectory"),
]

html_theme = "furo"
html_title = f"acms-fmu {__version__}"
html_static_path = []
