"""Session-wide test set-up.

CPython 3.11.7 (this machine's and CI's interpreter) keeps the AST constructor's recursion counter in
per-interpreter state, so two threads building ASTs at once can leave it unbalanced and one of them
raises "SystemError: AST constructor recursion depth mismatch" (python/cpython#106905, fixed in 3.12).
In a test session the main thread builds ASTs when pytest rewrites a module it imports late (e.g.
hypothesis in the terminal summary) while another thread formats a traceback (3.11's carets parse the
source line) or imports a rewritten module: seen as an INTERNALERROR at the end of a run whose tests all
passed. `ast.parse` is what both go through, so it is serialized here, in the test process only.
"""

from __future__ import annotations

import ast
import sys
import threading

if sys.version_info < (3, 12) and not getattr(ast.parse, "_mirrorfield_serialized", False):
    _lock = threading.RLock()  # re-entrant: a finalizer run by the GC mid-parse may parse again
    _parse = ast.parse

    def _serialized_parse(*args, **kwargs):
        with _lock:
            return _parse(*args, **kwargs)

    _serialized_parse._mirrorfield_serialized = True
    ast.parse = _serialized_parse
