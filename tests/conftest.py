"""Shared pytest configuration: a hypothesis profile fit for CI's two cores."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "screwplan",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("screwplan")
