"""Named experiments, presets, training through rl_games, deployment tests and rendering."""
