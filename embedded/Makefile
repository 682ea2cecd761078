# brach-drake MCU firmware.
#   make test          host unit tests + fuzzer under ASan/UBSan, then the STM32F427 build and its size check
#   make test-host     only the host tests (unit tests with the golden vectors, seeded fuzzer)
#   make sil           the software-in-the-loop firmware (build/host/brach_fw_sil) used by brach_drake.hardware.bridge
#   make sil-asan      the same under ASan/UBSan (build/host/brach_fw_sil_asan; BD_SIL_FIRMWARE selects it)
#   make lib           build/host/libbdfw.so (firmware core for ctypes cross-checks in tests/test_firmware.py)
#   make target        build/target/brach_fw.elf/.bin for the STM32F427 (arm-none-eabi-gcc)
#   make size-check    target build fits the MCU's flash and RAM
#   make bench         control-loop rate of the host build
#   make toolchain     install gcc-arm-none-eabi with apt-get when missing (root only; BD_NO_APT=1 forbids)
# Environment: FUZZ_SECONDS (per seed, default 0.7), BD_REQUIRE_TARGET=1 makes a missing cross compiler an error.

CC ?= gcc
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_OBJCOPY ?= arm-none-eabi-objcopy
B := build

CORE := firmware/protocol.c firmware/control.c firmware/estimator.c firmware/traj.c firmware/firmware.c
HDRS := $(wildcard firmware/*.h) $(wildcard target/*.h) tests/json_mini.h
WARN := -Wall -Wextra -Wshadow
HOST_CFLAGS := -std=c11 $(WARN) -Werror -Ifirmware
SAN := -g -O1 -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_SECONDS ?= 0.7
# every test binary runs under a time limit: a firmware step that never returns is a failure, not a hang
TEST_TIMEOUT := timeout --signal=KILL 120

# STM32F427xI: 2048 KB flash, 192 KB SRAM (SRAM1+2+3; the 64 KB CCM RAM is not used)
FLASH_LIMIT := 2097152
RAM_LIMIT := 196608
ARM_CFLAGS := -std=c11 -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -O2 $(WARN) -Wdouble-promotion -Werror \
  -Wno-override-init -ffunction-sections -fdata-sections -fno-common -Ifirmware
ARM_LDFLAGS := -Ttarget/stm32f427.ld -nostartfiles --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections \
  -Wl,-Map=$(B)/target/brach_fw.map
TARGET_SRC := $(CORE) firmware/main.c target/startup.c target/hal_stm32.c

.PHONY: all test test-host sil sil-asan lib target size-check bench toolchain clean

all: sil lib

$(B)/host $(B)/target:
	@mkdir -p $@

$(B)/host/test_main: $(CORE) tests/test_main.c tests/json_mini.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) tests/test_main.c tests/json_mini.c -lm -o $@

$(B)/host/fuzz: $(CORE) tests/fuzz.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) tests/fuzz.c -lm -o $@

$(B)/host/brach_fw_sil: $(CORE) firmware/main.c host/hal_sil.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) -O2 -g $(CORE) firmware/main.c host/hal_sil.c -lm -o $@

$(B)/host/brach_fw_sil_asan: $(CORE) firmware/main.c host/hal_sil.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) firmware/main.c host/hal_sil.c -lm -o $@

$(B)/host/libbdfw.so: $(CORE) $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) -O2 -fPIC -shared $(CORE) -lm -o $@

$(B)/host/bench: $(CORE) tests/bench.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) -O2 $(CORE) tests/bench.c -lm -o $@

sil: $(B)/host/brach_fw_sil
sil-asan: $(B)/host/brach_fw_sil_asan
lib: $(B)/host/libbdfw.so

test-host: $(B)/host/test_main $(B)/host/fuzz
	ASAN_OPTIONS=detect_leaks=1 $(TEST_TIMEOUT) $(B)/host/test_main test_vectors/golden.json
	for seed in 1 2 3; do $(TEST_TIMEOUT) $(B)/host/fuzz $$seed $(FUZZ_SECONDS) || exit 1; done

bench: $(B)/host/bench
	$(B)/host/bench

$(B)/target/brach_fw.elf: $(TARGET_SRC) $(HDRS) target/stm32f427.ld | $(B)/target
	$(ARM_CC) $(ARM_CFLAGS) $(TARGET_SRC) $(ARM_LDFLAGS) -lm -o $@

$(B)/target/brach_fw.bin: $(B)/target/brach_fw.elf
	$(ARM_OBJCOPY) -O binary $< $@

target: $(B)/target/brach_fw.bin

# flash = .isr_vector + .text + .data initialisers; RAM = .data + .bss + reserved stack
size-check: $(B)/target/brach_fw.elf
	@$(ARM_SIZE) -A $< | awk -v fl=$(FLASH_LIMIT) -v rl=$(RAM_LIMIT) ' \
	  $$1==".isr_vector"||$$1==".text"||$$1==".ARM.exidx" {flash+=$$2} \
	  $$1==".data" {flash+=$$2; ram+=$$2} $$1==".bss"||$$1=="._stack" {ram+=$$2} \
	  END { printf "target size: flash %d / %d bytes (%.1f%%), RAM %d / %d bytes (%.1f%%, incl. 8 KB stack)\n", \
	        flash, fl, 100*flash/fl, ram, rl, 100*ram/rl; \
	        if (flash > fl || ram > rl) { print "ERROR: the firmware does not fit the STM32F427"; exit 1 } }'

toolchain:
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  echo "cross compiler: $$($(ARM_CC) --version | head -n1)"; \
	elif [ "$$(id -u)" = 0 ] && [ -z "$(BD_NO_APT)" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing gcc-arm-none-eabi with apt-get ..."; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-arm-none-eabi libnewlib-arm-none-eabi) \
	    || echo "!!!!!!!! apt-get install of gcc-arm-none-eabi FAILED: the target build will be skipped !!!!!!!!"; \
	else \
	  echo "!!!!!!!! SKIPPING the cross-compiler install (not root, no apt-get, or BD_NO_APT set) !!!!!!!!"; \
	fi

test: test-host toolchain
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  $(MAKE) --no-print-directory target size-check; \
	elif [ -n "$(BD_REQUIRE_TARGET)" ]; then \
	  echo "ERROR: $(ARM_CC) not found and BD_REQUIRE_TARGET is set"; exit 1; \
	else \
	  echo "!!!!!!!! $(ARM_CC) NOT FOUND: STM32F427 build and size check SKIPPED !!!!!!!!"; \
	fi

clean:
	rm -rf $(B)
