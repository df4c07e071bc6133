"""What a person runs: the CSLAM controller, `crawler sim | replay | demo | gui`, and the figures they draw.

Every front end drives one `Controller` over any crawler behind the SDK's API (SimCrawler, the twin over REST,
the robot over REST or USB) and a FastSLAM; see docs/gui.md and docs/demo.md.
"""
from .controller import Controller, Snapshot

__all__ = ["Controller", "Snapshot"]
