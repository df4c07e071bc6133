# SCons build script of the host platform: the system gcc/g++ with AddressSanitizer and
# UndefinedBehaviorSanitizer on, so every firmware module test runs under both.
from SCons.Script import AlwaysBuild, Default, DefaultEnvironment

env = DefaultEnvironment()
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
env.Replace(AR="ar", AS="gcc", CC="gcc", CXX="g++", RANLIB="ranlib", SIZETOOL="size", PROGSUFFIX="")
env.Append(
    CCFLAGS=["-g", "-O1"] + SANITIZE,
    CXXFLAGS=["-std=gnu++17"],
    LINKFLAGS=SANITIZE + ["-pthread"],
)
target_bin = env.BuildProgram()
AlwaysBuild(env.Alias("exec", target_bin, "$SOURCE"))
Default([target_bin])
