"""The training stack of the learned policies (the deployed policy needs none of it)."""
