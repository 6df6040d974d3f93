"""Settings of the flipper board (ESP8266 running MicroPython): copy this file next to main.py.

Edit the Wi-Fi credentials before flashing; the rest are the defaults the host side assumes.
"""

# Wi-Fi network the board joins as a station (network.STA_IF).
WIFI_SSID = "your-ssid"
WIFI_PASSWORD = "your-password"

# Port the board listens on for flipper commands, UDP (and TCP, see below); ACKs come back from it.
PORT = 5005

# Also serve TCP on PORT (the host's tcp://HOST:PORT actuator): one message per line, one client at a time
# (a new connection replaces the old one), ACKs back on the connection. False: UDP only.
TCP = True

# Servo signal pins, as GPIO numbers (NodeMCU / Wemos D1 mini labels in brackets).
LEFT_PIN = 4   # D2
RIGHT_PIN = 5  # D1

# Servo angles in degrees (0..180) for each flipper's rest ("lowered") and flipping ("raised") positions.
# The two servos are mounted mirrored, so their raised angles move in opposite directions.
LEFT_LOWERED_DEG = 40
LEFT_RAISED_DEG = 100
RIGHT_LOWERED_DEG = 140
RIGHT_RAISED_DEG = 80

# Hobby-servo pulse: SERVO_MIN_MS at 0 deg to SERVO_MAX_MS at SERVO_RANGE_DEG, repeated at SERVO_FREQ_HZ.
SERVO_MIN_MS = 0.5
SERVO_MAX_MS = 2.5
SERVO_RANGE_DEG = 180
SERVO_FREQ_HZ = 50

# How long an UP keeps a flipper raised when the message names no hold_ms (the board lowers it afterwards).
HOLD_MS = 100

# With no accepted message (PING included) for this long, both flippers are lowered and seq tracking resets.
WATCHDOG_MS = 500

# Answer every accepted message with "ACK <seq>\n" to its sender.
ACK = True
