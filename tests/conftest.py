"""Suite-wide test settings.

Hypothesis: no per-example deadline and no "too slow" health check, since these 2-core
machines are shared and noisy (a slow example is not a failure; property tests here check
results, never time). Tests that pass their own @settings inherit this profile.
"""
from hypothesis import HealthCheck, settings

settings.register_profile("fapkit", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("fapkit")
