"""harness.testing: instruments for tests, benchmarks and recording demo cassettes.

Not part of the product: nothing in ``harness`` outside this package imports it
(``tests/test_layering.py`` checks). Users' own tests import it as the harness's do::

    from harness.testing import FakeServer, Fault, Reply

- :mod:`harness.testing.fake_server`: a local OpenAI-compatible server on 127.0.0.1 with
  scripted answers and faults (``python -m harness.testing.fake_server --port 18765``);
- :mod:`harness.testing.fake_policies`: the mock models' game policies (``mock-assertive``,
  ``mock-cautious``) that the server answers with.
- :mod:`harness.testing.registry`: a model registry file whose model the server serves
  (``write_registry``).
"""

__all__ = ["FakeServer", "Fault", "Reply", "ServerProcess", "ServerStats"]

_WHERE = {"Reply": "fake_policies", "FakeServer": "fake_server", "Fault": "fake_server",
          "ServerProcess": "fake_server", "ServerStats": "fake_server"}


def __getattr__(name: str):
    """The names above, imported on first use: importing the package does not import
    ``fake_server``, so ``python -m harness.testing.fake_server`` runs it once, without
    runpy's "found in sys.modules" RuntimeWarning."""
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
