"""The shipped checkpoints; the wheel installs this folder as the resource package `hybridplan._checkpoints`."""
