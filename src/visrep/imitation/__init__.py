"""Imitation policies on demonstrations (docs/methods/imitation.md): BC-MLP, VINN nearest neighbour, ABC."""
