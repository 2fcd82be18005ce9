"""PPO throughput on CarRacing (visrep raw pixels, frozen features, SB3 CnnPolicy): see visrep.bench.ppo."""

from visrep.bench.ppo import main

if __name__ == "__main__":
    raise SystemExit(main())
