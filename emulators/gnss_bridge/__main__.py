from archytas.node import run_node
from emulators.gnss_bridge.node import main

if __name__ == "__main__":
    run_node("gnss_bridge", main, "GNSS bridge: UBX and RTCM 3 on TCP, a pty and NTRIP")
