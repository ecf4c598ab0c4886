"""harness.testing: instruments for tests, benchmarks and recording demo cassettes.

Not part of the product: nothing in ``harness`` outside this package imports it
(``tests/test_layering.py`` checks). Users' own tests import it as the harness's do::

    from harness.testing import FakeServer, Fault, Reply

- :mod:`harness.testing.fake_server`: a local OpenAI-compatible server on 127.0.0.1 with
  scripted answers and faults (``python -m harness.testing.fake_server --port 18765``);
- :mod:`harness.testing.fake_policies`: the mock models' game policies (``mock-assertive``,
  ``mock-cautious``) that the server answers with.
"""

from harness.testing.fake_policies import Reply
from harness.testing.fake_server import FakeServer, Fault, ServerProcess, ServerStats

__all__ = ["FakeServer", "Fault", "Reply", "ServerProcess", "ServerStats"]
