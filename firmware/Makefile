# mobipulator firmware for the Arduino Uno (ATmega328P, 16 MHz), built with Debian's gcc-avr,
# avr-libc and arduino-core-avr (no IDE). Targets:
#   make                 firmware: $(BUILD)/mobipulator.hex and .elf, prints flash and RAM use
#   make native          the protocol codec compiled for this machine: $(BUILD)/native/parser_driver
#   make simlib          the simulation harness over libsimavr: $(BUILD)/libmpsim.so
#   make all-targets     all three
#   make flash PORT=/dev/ttyACM0
# BUILD may be any directory (the Python build() and the tests pass their own).

BUILD      ?= build
ARDUINO    ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR   := $(ARDUINO)/cores/arduino
VARIANT    := $(ARDUINO)/variants/standard
MCU        := atmega328p
F_CPU      := 16000000L
RAM_BYTES  := 2048
FLASH_BYTES := 32256
# At least 1 KB of RAM stays free for the stack.
RAM_LIMIT  := 1024

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size
HOSTCC  ?= gcc

# EXTRA_DEFS: e.g. -DSERVO_LEAD_TICKS=0 builds the edges-at-ISR-entry variant for the benchmark.
EXTRA_DEFS ?=
DEFS     := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
            $(EXTRA_DEFS)
INCLUDES := -I$(CORE_DIR) -I$(VARIANT) -Isrc
OPT      := -Os -ffunction-sections -fdata-sections -flto
WARN     := -Wall -Wextra
CFLAGS   := $(DEFS) $(INCLUDES) $(OPT) -std=gnu11
# DECIMAL_DIG: core 1.8.7's WString.cpp needs it and gcc-avr 5.4 does not define it.
CXXFLAGS := $(DEFS) $(INCLUDES) $(OPT) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
            -DDECIMAL_DIG=__DECIMAL_DIG__
ASFLAGS  := $(DEFS) $(INCLUDES) -x assembler-with-cpp -flto
LDFLAGS  := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))

APP_C    := src/protocol.c
APP_CXX  := src/servo_timer.cpp src/mobipulator.cpp
APP_OBJ  := $(patsubst src/%,$(BUILD)/app/%.o,$(APP_C) $(APP_CXX))
HEADERS  := $(wildcard src/*.h)

.PHONY: firmware native simlib all-targets size flash clean

firmware: $(BUILD)/mobipulator.hex size

all-targets: firmware native simlib

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) -w -c $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) -w -c $< -o $@

$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(CC) $(ASFLAGS) -c $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

$(BUILD)/app/%.c.o: src/%.c $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(CFLAGS) $(WARN) -Werror -c $< -o $@

$(BUILD)/app/%.cpp.o: src/%.cpp $(HEADERS)
	@mkdir -p $(@D)
	$(CXX) $(CXXFLAGS) $(WARN) -Werror -c $< -o $@

$(BUILD)/mobipulator.elf: $(APP_OBJ) $(BUILD)/core.a
	$(CC) $(LDFLAGS) $(APP_OBJ) $(BUILD)/core.a -lm -o $@

$(BUILD)/mobipulator.hex: $(BUILD)/mobipulator.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

# Berkeley format: flash = text + data, static RAM = data + bss.
size: $(BUILD)/mobipulator.elf
	@$(SIZE) -B $< | awk 'NR == 2 { flash = $$1 + $$2; ram = $$2 + $$3; \
	  printf "firmware-size: flash %d of %d bytes, ram %d of %d bytes\n", \
	         flash, $(FLASH_BYTES), ram, $(RAM_BYTES); \
	  if (ram > $(RAM_BYTES) - $(RAM_LIMIT)) { \
	    printf "error: static RAM %d leaves less than %d bytes free\n", ram, $(RAM_LIMIT); exit 1 } \
	  if (flash > $(FLASH_BYTES)) { print "error: flash full"; exit 1 } }'

# The codec as a native program (sanitizers catch any out-of-bounds access in the fuzz tests).
NATIVE_FLAGS := -std=c99 -O1 -g -Wall -Wextra -Werror -fsanitize=address,undefined \
                -fno-sanitize-recover=all -Isrc

native: $(BUILD)/native/parser_driver

$(BUILD)/native/parser_driver: test/parser_driver.c src/protocol.c $(HEADERS)
	@mkdir -p $(@D)
	$(HOSTCC) $(NATIVE_FLAGS) test/parser_driver.c src/protocol.c -o $@

simlib: $(BUILD)/libmpsim.so

$(BUILD)/libmpsim.so: sim/mpsim.c
	@mkdir -p $(@D)
	$(HOSTCC) -std=gnu11 -O2 -g -Wall -Wextra -Werror -fPIC -shared -I/usr/include/simavr \
	  $< -o $@ -lsimavr

PORT ?= /dev/ttyACM0
flash: $(BUILD)/mobipulator.hex
	avrdude -p atmega328p -c arduino -P $(PORT) -b 115200 -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
