"""Plant of the paper's Sect. 2 (pure core) and the simulator process (shell)."""
from protocol import jitcache as _jitcache

_jitcache.configure()
