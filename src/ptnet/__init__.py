"""ptnet: physically feasible vehicle trajectory prediction."""
