"""Pictures of results: single figures, the README's figure set and the animation."""
