"""harness.web: the game in the browser (``harness play``) and the run viewer (``harness view``).

The simulation runs on the server at 20 Hz with :mod:`harness.game` itself (one
:class:`~harness.game.episode.Episode` per game, each person seated as an
:class:`~harness.game.episode.ExternalPolicy`); the page only draws the states it is sent and
sends key states. Every finished game is appended to a data set in the documented format
(docs/data-format.md). See docs/web.md.
"""
