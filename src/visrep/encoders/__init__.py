"""visrep.encoders"""
