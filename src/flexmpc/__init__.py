"""flexmpc: neural-network-based adaptive MPC for flexure-based roll-to-roll contact printing."""

__version__ = "0.1.0"
