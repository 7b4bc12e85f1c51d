"""Local sockets: the AF_UNIX helpers shared by the daemon's API and the simulator's control
socket."""
