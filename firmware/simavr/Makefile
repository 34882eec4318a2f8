# Firmware-in-the-loop harness on simavr (Debian: simavr, libsimavr-dev, libsimavrparts1, libelf-dev).
CFLAGS ?= -O2 -Wall
harness: harness.c
	$(CC) $(CFLAGS) -I/usr/include/simavr -I/usr/include/simavr/avr -o $@ $< -lsimavr -lelf -lutil -lpthread
clean:
	rm -f harness
