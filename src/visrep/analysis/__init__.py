"""visrep.analysis"""
