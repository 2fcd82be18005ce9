"""Expert-dataset bytes per frame on disk against raw uint8, and load speed: see visrep.bench.dataset."""

from visrep.bench.dataset import main

if __name__ == "__main__":
    raise SystemExit(main())
