"""The town against real recordings: driving statistics and stopped leaders."""
