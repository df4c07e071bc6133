"""Dev-platform class for the offline AVR platform: nothing to install, the toolchain is Debian's."""
from platformio.public import PlatformBase


class AvrdebianPlatform(PlatformBase):
    def is_embedded(self):
        return True
