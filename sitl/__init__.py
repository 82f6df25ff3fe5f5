"""Harness: the only package that imports both simulator and flightsw."""
from protocol import jitcache as _jitcache

_jitcache.configure()
