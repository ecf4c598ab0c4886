"""Suite-wide test settings."""

from hypothesis import settings

# Property tests check behaviour, not speed: no per-example deadline (CI machines are shared).
settings.register_profile("harness", deadline=None)
settings.load_profile("harness")
