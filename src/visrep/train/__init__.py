"""visrep.train"""
