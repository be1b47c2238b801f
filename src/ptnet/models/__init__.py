"""Prediction nets: encoder, heads, the Pure Pursuit decoder, and the models built from them."""
