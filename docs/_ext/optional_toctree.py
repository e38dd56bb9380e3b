"""``optional-toctree``: a glob toctree whose patterns may match nothing yet.

Sphinx warns for a glob pattern that matches no document (``toctree glob pattern 'guide/*' didn't match any
documents``), and in Sphinx 9 that warning has no type, so ``suppress_warnings`` cannot name it.  The user guide and
the results pages are written on other branches: this directive drops the patterns that match nothing and is
otherwise the ``toctree`` directive (a pattern that matches a page lists it, as ``:glob:`` does).  Entries that
are not patterns are kept as they are, so a missing named page is still an error.
"""

from __future__ import annotations

from docutils.statemachine import StringList
from sphinx.directives.other import TocTree, glob_re
from sphinx.util import docname_join
from sphinx.util.matching import patfilter


class OptionalTocTree(TocTree):
    def run(self):
        env = self.env
        kept = []
        for entry in self.content:
            pattern = entry.strip()
            if pattern and glob_re.match(pattern):
                if not patfilter(env.found_docs, docname_join(env.docname, pattern)):
                    continue
            kept.append(entry)
        self.options["glob"] = True
        self.content = StringList(kept, source=env.docname)
        if not any(e.strip() for e in kept):
            return []
        return super().run()


def setup(app):
    app.add_directive("optional-toctree", OptionalTocTree)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

