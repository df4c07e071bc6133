"""PlatformIO custom test runner: GoogleTest from Debian's libgtest-dev instead of the registry's package.

PlatformIO's own googletest runner would add `google/googletest` from its registry; this one links the
system's libgtest + libgtest_main and keeps the stock runner's output parser (so `pio test` counts cases).
"""
from platformio.test.runners.googletest import GoogletestTestRunner


class CustomTestRunner(GoogletestTestRunner):
    EXTRA_LIB_DEPS = None

    def configure_build_env(self, env):
        env.Append(LIBS=["gtest_main", "gtest"], LINKFLAGS=["-pthread"])
        return env
