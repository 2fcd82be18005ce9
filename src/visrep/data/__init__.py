"""visrep.data"""
