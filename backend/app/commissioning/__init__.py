"""The one-action commissioning of a payload."""
