"""harness.testing: instruments for tests, benchmarks and recording demo cassettes.

Not part of the product: nothing in ``harness`` outside this package imports it
(``tests/test_layering.py`` checks). Users' own tests import it as the harness's do::

    from harness.testing import FakeServer, Fault, Reply

- :mod:`harness.testing.fake_server`: a local OpenAI-compatible server on 127.0.0.1 with
  scripted answers and faults (``python -m harness.testing.fake_server --port 18765``);
- :mod:`harness.testing.fake_policies`: the mock models' game policies (``mock-assertive``,
  ``mock-cautious``) that the server answers with.
"""

from typing import Any

__all__ = ["FakeServer", "Fault", "Reply", "ServerProcess", "ServerStats"]


def __getattr__(name: str) -> Any:
    """The package's names, imported on first use: ``python -m harness.testing.fake_server``
    then runs the module without the package having imported it first (runpy's
    RuntimeWarning "found in sys.modules after import of package", issue 31)."""
    if name == "Reply":
        from harness.testing.fake_policies import Reply

        return Reply
    if name in __all__:
        from harness.testing import fake_server

        return getattr(fake_server, name)
    raise AttributeError(f"module 'harness.testing' has no attribute {name!r}")
