# Builds the relay firmware with Debian's arduino-mk (packages arduino-mk, arduino-core-avr, gcc-avr,
# avr-libc): `make` -> build-mega-atmega2560/allbot_relay.hex (and .elf, which the simavr harness runs).
# Upload to a board with `make upload MONITOR_PORT=/dev/ttyACM0`.
BOARD_TAG    = mega
BOARD_SUB    = atmega2560
ARDUINO_DIR ?= /usr/share/arduino
ARDUINO_LIBS =
OBJDIR       = build-mega-atmega2560
TARGET       = allbot_relay
# Debian's avr-gcc 5.4 headers lack DECIMAL_DIG, which the 1.8.19 core's WString.cpp needs (we use no String).
CPPFLAGS    += -DDECIMAL_DIG=17
# A test build with another configuration: make RELAY_CONFIG=/abs/path/config.h OBJDIR=build-variant
ifdef RELAY_CONFIG
CPPFLAGS    += -DRELAY_CONFIG='"$(RELAY_CONFIG)"'
endif
include /usr/share/arduino/Arduino.mk
