"""Pixel-RL throughput (replay memory, render fps, update speed fp32 vs bf16): ``visrep bench throughput``."""

import sys

from visrep.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "throughput", *sys.argv[1:]]))
