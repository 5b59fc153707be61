"""Session-wide test set-up.

CPython 3.11.7 (this machine's and CI's interpreter) keeps the AST constructor's recursion counter in
per-interpreter state, so two threads building ASTs at once can leave it unbalanced and one of them
raises "SystemError: AST constructor recursion depth mismatch" (python/cpython#106905, fixed in 3.12).
In a test session the main thread builds ASTs when pytest rewrites a module it imports late (e.g.
hypothesis in the terminal summary) while another thread formats a traceback (3.11's carets parse the
source line) or imports a rewritten module: seen as an INTERNALERROR at the end of a run whose tests all
passed, and (with only a lock) a garbage collection mid-parse whose finalizer's error report parses again on the
same thread. `ast.parse` is what they go through: it is serialized here, with the collector held off, in the
test process only.
"""

from __future__ import annotations

import ast
import gc
import sys
import threading

if sys.version_info < (3, 12) and not getattr(ast.parse, "_mirrorfield_serialized", False):
    _lock = threading.RLock()
    _parse = ast.parse

    def _serialized_parse(*args, **kwargs):
        # The garbage collector is held off too: a collection while the AST objects are being built can run a
        # finalizer whose "Exception ignored" report formats a traceback, which parses again on this very
        # thread and resets the counter under the outer parse (seen with the lock alone).
        with _lock:
            collecting = gc.isenabled()
            gc.disable()
            try:
                return _parse(*args, **kwargs)
            finally:
                if collecting:
                    gc.enable()

    _serialized_parse._mirrorfield_serialized = True
    ast.parse = _serialized_parse

# Hypothesis's pytest plugin imports this module in the terminal summary, after every test: imported now, it is
# not rewritten (parsed) at the very end while the session's threads and finalizers are winding down.
try:
    import hypothesis.internal.observability  # noqa: F401
except ImportError:  # hypothesis is a test extra; without it its plugin is not loaded either
    pass
