"""Dev-platform class for host builds of firmware modules (unit tests)."""
from platformio.public import PlatformBase


class NativegtestPlatform(PlatformBase):
    def is_embedded(self):
        return False
