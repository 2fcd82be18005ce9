"""visrep.envs"""
