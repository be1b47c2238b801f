"""The decoder floor (ground-truth profiles through the decoder) and the manoeuvre classes it
is reported by."""
