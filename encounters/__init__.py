"""The encounter layer: cards, geometry, the loop, perception modes, metrics, campaigns, CLI."""
