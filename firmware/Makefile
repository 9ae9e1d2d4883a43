# cbrc firmware (ATmega328P, 16 MHz), its simavr harness and the host test of the codec.
#   make            build/cbrc.elf, build/cbrc.hex, build/cbrc-sim (the simavr harness)
#   make HALF_STEP=1  half steps instead of full steps
#   make B=build-bench MIN_INTERVAL_TICKS=1  no step-rate limit (to measure the real maximum)
#   make host-test  the codec checked against ../mcu-proto/testdata/vectors.txt
#   make fuzz-test  property test of the decoder and link under ASan/UBSan (test/fuzz_decoder.c)
MCU := atmega328p
F_CPU := 16000000UL
HALF_STEP ?= 0
BUILD_ID ?= $(shell git rev-parse --short=8 HEAD 2>/dev/null || echo 0)
B ?= build
MIN_INTERVAL_TICKS ?= 200
AVR_CC := avr-gcc
AVR_OBJCOPY := avr-objcopy
CFLAGS_AVR := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror \
	-DHALF_STEP=$(HALF_STEP) -DMIN_INTERVAL_TICKS=$(MIN_INTERVAL_TICKS)u -DBUILD_ID=0x$(BUILD_ID)ul -ffunction-sections -fdata-sections -I/usr/include/simavr/avr
SIM_CFLAGS := -O2 -Wall -Wextra $(shell pkg-config --cflags simavr)
SIM_LIBS := $(shell pkg-config --libs simavr) -lelf -lpthread -lutil

all: $(B)/cbrc.elf $(B)/cbrc.hex $(B)/cbrc-sim

$(B):
	mkdir -p $(B)

$(B)/cbrc.elf: src/main.c src/proto.c src/proto.h src/mmcu.c Makefile | $(B)
	$(AVR_CC) $(CFLAGS_AVR) -Wl,--gc-sections -Wl,--section-start=.mmcu=0x910000 -Wl,--undefined=_mmcu \
		-o $@ src/main.c src/proto.c src/mmcu.c
	avr-size $@ || true

$(B)/cbrc.hex: $(B)/cbrc.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom -R .mmcu $< $@

$(B)/cbrc-sim: sim/harness.c | $(B)
	cc $(SIM_CFLAGS) -o $@ sim/harness.c $(SIM_LIBS)

$(B)/host-test: test/host_test.c src/proto.c src/proto.h | $(B)
	cc -O1 -Wall -Wextra -Werror -std=c99 -o $@ test/host_test.c src/proto.c

host-test: $(B)/host-test
	./$(B)/host-test ../mcu-proto/testdata/vectors.txt

$(B)/fuzz-decoder: test/fuzz_decoder.c src/proto.c src/proto.h | $(B)
	cc -O1 -g -Wall -Wextra -Werror -std=c99 -fsanitize=address,undefined -fno-sanitize-recover=all \
		-o $@ test/fuzz_decoder.c src/proto.c

fuzz-test: $(B)/fuzz-decoder
	./$(B)/fuzz-decoder

clean:
	rm -rf $(B)

.PHONY: all clean host-test fuzz-test
