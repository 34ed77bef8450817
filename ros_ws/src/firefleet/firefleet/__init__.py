"""firefleet: the command line and the batch simulator that tie the packages together."""
