"""Data sources: the synthetic scene, the real samples beside the checkout, later bags and MulRan."""
