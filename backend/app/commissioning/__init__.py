"""The one-action commissioning of a payload (issue 13)."""
