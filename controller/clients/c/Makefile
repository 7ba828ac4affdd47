# The reference CF controller (docs/protocol.md). -ffp-contract=off keeps a*b+c two roundings, as in
# Python, so that the outputs equal the Python CF's bit for bit.
CC ?= gcc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -pedantic -ffp-contract=off
SRC = pc_cf_controller.c hmac_sha256.c json_scan.c

pc_cf_controller: $(SRC) hmac_sha256.h json_scan.h
	$(CC) $(CFLAGS) -o $@ $(SRC) -lm

clean:
	rm -f pc_cf_controller
