"""The analyser: profiles, boundary layers and model fits of any rod table."""
