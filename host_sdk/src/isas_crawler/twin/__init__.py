"""The digital twin's Yún Linux side: login shell and Bridge daemon on the rig's pty, REST front, world coupling.

`Twin` (runner.py) starts all of it around the hil rig running the real firmware ELF; see docs/twin.md.
Imported lazily so that the bridge daemon process starts without loading the SDK's numerical modules.
"""

__all__ = ["Twin", "TwinError"]


def __getattr__(name):
    if name in __all__:
        from . import runner
        return getattr(runner, name)
    raise AttributeError(name)
