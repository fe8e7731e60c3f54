"""The HIL simulator: elastic-cable plant behind virtual actuator nodes on any python-can bus."""
