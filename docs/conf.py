"""Sphinx configuration of the toolbox's documentation.

Build (as .ci/run does): ``python -m sphinx -W --keep-going -b html docs docs/_build``.  Every warning is an
error and every cross-reference must resolve (``nitpicky``); the few targets that cannot resolve offline are
listed below by name, each with its reason.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))  # toolbox_api (the API reference's helpers)

from numpydoc.xref import DEFAULT_LINKS  # noqa: E402

import toolbox  # noqa: E402

project = "vpmff-toolbox"
author = "the vpmff-toolbox authors"
copyright = "the vpmff-toolbox authors, BSD-3-Clause"
release = toolbox.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_nb",  # Markdown pages (MyST) and the notebooks; it loads myst_parser itself
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",  # [source] links to the highlighted module source, offline
    "numpydoc",
    "toolbox_api",  # re-export tables, undocumented constants, references to re-exported names (docs/_ext)
]

# The getting-started page's Python example is run by tests/test_docs.py (as tests/test_studies.py runs the
# README's), not by sphinx.ext.doctest: the test suite already runs in CI, a doctest build would be a second one.

# --- sources -------------------------------------------------------------------------------------------------
# docs/notebooks is a symlink to ../notebooks (Sphinx follows symlinked folders), so the notebooks stay where the
# tests and users run them.  notebooks/README.md is the folder's GitHub landing text and is included on purpose:
# it is the gallery's index page (its table says which study each notebook runs).
# jupyter_execute: myst-nb writes it beside the output folder (docs/_build), i.e. inside the sources
exclude_patterns = ["_build", "jupyter_execute", "**/.ipynb_checkpoints", ".venv"]
templates_path = ["_templates"]
root_doc = "index"

# --- MyST ----------------------------------------------------------------------------------------------------
# heading anchors so that [text](page.md#a-heading) links between pages resolve as they do on GitHub
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]

# A page's link to a Markdown file of the repository outside docs/ ([README](../README.md)) works on GitHub, and is
# no page of this site: MyST then renders its text as plain text; the ignore below is for exactly those targets (a
# broken link between pages inside docs/ is still an error).  A link to another file (../toolbox/core/loop.py)
# becomes a download of that file, as MyST does for any existing non-page file.
_OUTSIDE_DOCS = [("myst", re.escape(str(HERE.parent)) + r"/(?!docs/).+")]

# --- notebooks -----------------------------------------------------------------------------------------------
# The notebooks are stored without outputs and rendered as they are: executing the 14 of them takes minutes on
# two cores, and tests/test_notebooks.py already executes every one in CI (a notebook that errors fails there).
nb_execution_mode = "off"

# --- autodoc / autosummary -----------------------------------------------------------------------------------
# One generated page per module (docs/api/generated/, gitignored, made anew each build from the list in api.rst;
# api.rst, not .md: autosummary_generate finds the module list only in reST ".. autosummary::" blocks).
autosummary_generate = True
autosummary_imported_members = False  # each object is described once, in the module that defines it
autodoc_member_order = "bysource"
# Signatures keep their annotations; the parameter types are the docstrings' (numpydoc) so they are not repeated
autodoc_typehints = "signature"

# --- numpydoc ------------------------------------------------------------------------------------------------
numpydoc_show_class_members = False  # autodoc's :members: lists them; numpydoc's table would repeat them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = True  # the types in Parameters/Returns become cross-references (nitpicky checks them)
# numpydoc's own aliases point into the Python and NumPy inventories (":class:`python:dict`",
# ":term:`python:iterable`"), which need intersphinx; offline the same words are plain names: builtins (which
# Sphinx resolves) or glossary words (nitpick_ignore below).
numpydoc_xref_aliases = {word: re.sub(r"^:\w+:`(?:[^<`]*<)?(?:python:|numpy:)?([^>`]*)>?`$", r"\1", link)
                         for word, link in DEFAULT_LINKS.items()}
numpydoc_xref_aliases.update({
    "bool": "bool", "boolean": "bool", "callable": "callable", "scalar": "scalar", "array_like": "array_like",
    "array-like": "array_like",
    # the short names docstrings use for the toolbox's own types
    "Scenario": "toolbox.scenario.Scenario",
    "Result": "toolbox.run.single.Result",
    "Run": "toolbox.run.simulate.Run",
    "Method": "toolbox.assembly.methods.Method",
    # the types of other libraries, by their short names (nitpick_ignore_regex below)
    "DataFrame": "pandas.DataFrame",
    "Path": "pathlib.Path",
    # the toolbox's classes that "Returns" and "Raises" sections name without their module
    "Loop": "toolbox.core.loop.Loop",
    "StateError": "toolbox.learning.state.StateError",
    "ILCConvergenceError": "toolbox.parts.ilc.ILCConvergenceError",
})
# the toolbox's errors and warnings, as their "Raises" and "Warns" sections name them (unique names)
numpydoc_xref_aliases.update({name: f"toolbox.errors.{name}" for name, obj in vars(toolbox.errors).items()
                              if isinstance(obj, type) and issubclass(obj, Warning | Exception)})
# words of a type description that are prose, not types ("float, optional", "list of (lo, hi) tuples", ...)
numpydoc_xref_ignore = {"optional", "default", "of", "or", "shape", "type", "length", "the", "a", "an", "and",
                        "with", "each", "one", "per", "every", "same", "as", "to", "in", "by", "for", "from",
                        "tuples", "vectors", "entries", "brackets", "column",
                        # the names of a tuple's elements, as in "(lo, hi)", "(amplitude, gain)", "(nb, na)"
                        "lo", "hi", "amplitude", "gain", "f1", "f2", "nb", "na", "name", "toml", ".toml", "scenario",
                        "method", "estimator", "module", "casadi"}
# --- nitpicky, and what cannot resolve offline -----------------------------------------------------------------
# intersphinx would fetch the inventories of Python, numpy, CasADi and python-control at build time; the build
# machines reach package registries only, so the references into those libraries are named here instead, each
# pattern as narrow as the references the docstrings and signatures make (measured: a build with no ignores
# reports exactly these targets).  Python's builtins (int, str, None, typing.Any) need no entry: Sphinx resolves
# them itself.
nitpicky = True
nitpick_ignore = [
    # Python's glossary words that "Parameters" sections use as types ("callable", "sequence of float")
    *[("py:obj", word) for word in ("callable", "iterable", "sequence", "mapping", "path")],
    # a private TypeVar in the cache's signatures: not a documented name
    ("py:class", "toolbox.core.cache._T"),
]
nitpick_ignore_regex = _OUTSIDE_DOCS + [
    # the standard library's abstract types, paths and modules in signatures (no Python inventory offline)
    (r"py:(class|obj|func)", r"(collections\.abc|pathlib|types|itertools)\.\w+"),
    # numpy.ndarray, in signatures and as the docstrings' "ndarray"
    (r"py:(class|obj)", r"numpy\.ndarray"),
    # python-control's systems (control.TransferFunction, control.xferfcn.TransferFunction, control.StateSpace, ...)
    (r"py:(class|obj)", r"control\.(\w+\.)?\w+"),
    # CasADi's Function (casadi.casadi.Function in signatures)
    (r"py:(class|obj)", r"casadi\.(casadi\.)?\w+"),
    # pandas' DataFrame and matplotlib's Figure (results as tables and figures)
    (r"py:(class|obj)", r"pandas\.DataFrame|matplotlib\.figure\.Figure"),
]

# --- HTML ----------------------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"vpmff-toolbox {release}"
html_static_path: list[str] = []
