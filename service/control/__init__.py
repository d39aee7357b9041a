"""The control core: state estimation, the controller step, command safety."""
