"""Import libsumo with its SWIG import-time DeprecationWarnings silenced.

libsumo 1.25.0's SWIG module warns "builtin type SwigPyPacked has no __module__ attribute" while it
is being imported; under `-W error` (the test suite's setting) that warning is raised inside the
extension's init and the interpreter segfaults. Only these messages are ignored, only here.
"""

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings(
        "ignore",
        message=r"builtin type (SwigPyPacked|SwigPyObject|swigvarlink) has no __module__",
        category=DeprecationWarning,
    )
    import libsumo

__all__ = ["libsumo"]
