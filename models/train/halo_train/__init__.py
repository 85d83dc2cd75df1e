"""Student detector, target-capacity filter pruning and training for halo."""
