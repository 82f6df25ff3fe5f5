"""Flight software: controller core (pure) and the flight-software process (shell)."""
from protocol import jitcache as _jitcache

_jitcache.configure()
