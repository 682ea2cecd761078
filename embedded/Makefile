# brach-drake MCU firmware.
#   make test          host unit tests + fuzzers under ASan/UBSan, then the STM32F427 build, its size check and the PIL image
#   make test-host     only the host tests (unit tests with the golden vectors, seeded byte fuzzer, stateful
#                      session fuzzer tests/fuzz_session.c)
#   make sil           the software-in-the-loop firmware (build/host/brach_fw_sil) used by brach_drake.hardware.bridge
#   make sil-asan      the same under ASan/UBSan (build/host/brach_fw_sil_asan; BD_SIL_FIRMWARE selects it)
#   make lib           build/host/libbdfw.so (firmware core for ctypes cross-checks in tests/test_firmware.py)
#   make target        build/target/brach_fw.elf/.bin for the STM32F427 (arm-none-eabi-gcc)
#   make size-check    target build fits the MCU's flash and RAM
#   make pil           build/pil/brach_fw_pil.elf: the same core for QEMU's MPS2 AN386 (Cortex-M4F), processor in
#                      the loop (brach_drake.hardware.pil, diagrams/pil.py); memory cut to the STM32F427's sizes
#   make qemu          install qemu-system-arm with apt-get when missing (like `toolchain`)
#   make bench         control-loop rate of the host build
#   make toolchain     install gcc-arm-none-eabi with apt-get when missing (needs root or sudo; BD_NO_APT=1 forbids);
#                      `make test` runs it first
#   make coverage      gcov line coverage of the firmware core by the unit tests and the stateful fuzzer
#                      (COVERAGE_UNIT_TESTS=0: the fuzzer alone)
# Environment: FUZZ_SECONDS (per seed, default 0.7), FUZZ_SESSION_TICKS (stateful fuzzer, per seed, 200000), BD_REQUIRE_TARGET=1 makes a missing cross compiler an error.

# make's built-in CC (cc) would win over `CC ?= gcc`: gcc unless the caller chose a compiler
ifeq ($(origin CC),default)
CC = gcc
endif
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_OBJCOPY ?= arm-none-eabi-objcopy
B := build

CORE := firmware/protocol.c firmware/control.c firmware/estimator.c firmware/traj.c firmware/firmware.c \
  firmware/swing_model_gen.c firmware/ekf.c firmware/onboard_mpc.c
HDRS := $(wildcard firmware/*.h) $(wildcard target/*.h) tests/json_mini.h
WARN := -Wall -Wextra -Wshadow
HOST_CFLAGS := -std=c11 $(WARN) -Werror -Ifirmware
SAN := -g -O1 -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_SECONDS ?= 0.7
FUZZ_SESSION_TICKS ?= 200000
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

.PHONY: all test test-host sil sil-asan lib target size-check bench toolchain qemu pil coverage clean

all: sil lib

$(B)/host $(B)/target:
	@mkdir -p $@

$(B)/host/test_main: $(CORE) tests/test_main.c tests/json_mini.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) tests/test_main.c tests/json_mini.c -lm -o $@

$(B)/host/fuzz: $(CORE) tests/fuzz.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) tests/fuzz.c -lm -o $@

$(B)/host/fuzz_session: $(CORE) tests/fuzz_session.c $(HDRS) | $(B)/host
	$(CC) $(HOST_CFLAGS) $(SAN) $(CORE) tests/fuzz_session.c -lm -o $@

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

test-host: $(B)/host/test_main $(B)/host/fuzz $(B)/host/fuzz_session
	ASAN_OPTIONS=detect_leaks=1 $(TEST_TIMEOUT) $(B)/host/test_main test_vectors/golden.json
	for seed in 1 2 3; do $(TEST_TIMEOUT) $(B)/host/fuzz $$seed $(FUZZ_SECONDS) || exit 1; done
	for seed in 1 2; do $(TEST_TIMEOUT) $(B)/host/fuzz_session $$seed $(FUZZ_SESSION_TICKS) || exit 1; done

# line coverage (gcov) of the core by test_main and fuzz_session together (the same instrumented objects, no
# sanitizers, -O0); build/coverage/summary.txt has the numbers, build/coverage/*.gcov the annotated lines
COV := $(B)/coverage
COVERAGE_TICKS ?= 1000000
COVERAGE_UNIT_TESTS ?= 1 # 0: the stateful fuzzer alone
coverage: | $(B)/host
	@rm -rf $(COV) && mkdir -p $(COV)
	cd $(COV) && for f in $(CORE); do $(CC) $(HOST_CFLAGS:-Ifirmware=-I$(CURDIR)/firmware) -O0 --coverage -c $(CURDIR)/$$f \
	  -o $$(basename $$f .c).o || exit 1; done
	$(CC) $(HOST_CFLAGS) -O0 --coverage $(COV)/*.o tests/test_main.c tests/json_mini.c -lm -o $(COV)/test_main
	$(CC) $(HOST_CFLAGS) -O0 --coverage $(COV)/*.o tests/fuzz_session.c -lm -o $(COV)/fuzz_session
	$(if $(filter 1,$(COVERAGE_UNIT_TESTS)),$(TEST_TIMEOUT) $(COV)/test_main test_vectors/golden.json > $(COV)/test_main.log)
	$(TEST_TIMEOUT) $(COV)/fuzz_session 1 $(COVERAGE_TICKS) > $(COV)/fuzz_session.log
	@cd $(COV) && gcov $(notdir $(CORE:.c=.o)) 2>/dev/null \
	  | awk '/^File .*firmware\/.*\.c/ {f=$$2} /^Lines executed/ && f {sub("executed:", "", $$2); print f, $$2, $$3, $$4; f=""}' \
	  | tr -d "'" | tee summary.txt

bench: $(B)/host/bench
	$(B)/host/bench

$(B)/target/brach_fw.elf: $(TARGET_SRC) $(HDRS) target/stm32f427.ld | $(B)/target
	$(ARM_CC) $(ARM_CFLAGS) $(TARGET_SRC) $(ARM_LDFLAGS) -lm -o $@

$(B)/target/brach_fw.bin: $(B)/target/brach_fw.elf
	$(ARM_OBJCOPY) -O binary $< $@

target: $(B)/target/brach_fw.bin

# processor in the loop: the core and main.c unchanged, the PIL board's HAL, start-up and linker script
PIL_SRC := $(CORE) firmware/main.c pil/startup.c pil/hal_pil.c
$(B)/pil:
	@mkdir -p $@
$(B)/pil/brach_fw_pil.elf: $(PIL_SRC) $(HDRS) pil/board.h pil/mps2_an386.ld | $(B)/pil
	$(ARM_CC) $(ARM_CFLAGS) $(PIL_SRC) -Tpil/mps2_an386.ld -nostartfiles --specs=nano.specs --specs=nosys.specs \
	  -Wl,--gc-sections -Wl,-Map=$(B)/pil/brach_fw_pil.map -lm -o $@
pil: $(B)/pil/brach_fw_pil.elf

# flash = .isr_vector + .text + .data initialisers; RAM = .data + .bss + reserved stack
size-check: $(B)/target/brach_fw.elf
	@$(ARM_SIZE) -A $< | awk -v fl=$(FLASH_LIMIT) -v rl=$(RAM_LIMIT) ' \
	  $$1==".isr_vector"||$$1==".text"||$$1==".ARM.exidx" {flash+=$$2} \
	  $$1==".data" {flash+=$$2; ram+=$$2} $$1==".bss"||$$1=="._stack" {ram+=$$2} \
	  END { printf "target size: flash %d / %d bytes (%.1f%%), RAM %d / %d bytes (%.1f%%, incl. 8 KB stack)\n", \
	        flash, fl, 100*flash/fl, ram, rl, 100*ram/rl; \
	        if (flash > fl || ram > rl) { print "ERROR: the firmware does not fit the STM32F427"; exit 1 } }'

# as root apt-get runs directly, otherwise through sudo if sudo works without a password prompt (sudo -n)
toolchain:
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  echo "cross compiler: $$($(ARM_CC) --version | head -n1)"; \
	elif [ -z "$(BD_NO_APT)" ] && command -v apt-get >/dev/null 2>&1 && \
	     { [ "$$(id -u)" = 0 ] && as=env || { command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null && as="sudo -n"; }; }; then \
	  echo "installing gcc-arm-none-eabi with apt-get ($$as) ..."; \
	  ($$as apt-get update -qq && $$as env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-arm-none-eabi libnewlib-arm-none-eabi) \
	    || echo "!!!!!!!! apt-get install of gcc-arm-none-eabi FAILED: the target build will be skipped !!!!!!!!"; \
	else \
	  echo "!!!!!!!! SKIPPING the cross-compiler install (needs root or sudo, and apt-get; or BD_NO_APT is set) !!!!!!!!"; \
	fi

# qemu-system-arm for the processor-in-the-loop tests (tests/test_pil.py), installed like the toolchain
qemu:
	@if command -v qemu-system-arm >/dev/null 2>&1; then \
	  echo "emulator: $$(qemu-system-arm --version | head -n1)"; \
	elif [ -z "$(BD_NO_APT)" ] && command -v apt-get >/dev/null 2>&1 && \
	     { [ "$$(id -u)" = 0 ] && as=env || { command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null && as="sudo -n"; }; }; then \
	  echo "installing qemu-system-arm with apt-get ($$as) ..."; \
	  ($$as apt-get update -qq && $$as env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm) \
	    || echo "!!!!!!!! apt-get install of qemu-system-arm FAILED: the PIL tests will fail !!!!!!!!"; \
	else \
	  echo "!!!!!!!! qemu-system-arm is missing and cannot be installed (needs root or sudo, and apt-get; or BD_NO_APT is set): as root run apt-get install -y qemu-system-arm !!!!!!!!"; \
	fi

test: test-host toolchain
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  $(MAKE) --no-print-directory target size-check pil; \
	elif [ -n "$(BD_REQUIRE_TARGET)" ]; then \
	  echo "ERROR: $(ARM_CC) not found and BD_REQUIRE_TARGET is set"; exit 1; \
	else \
	  echo "!!!!!!!! $(ARM_CC) NOT FOUND: STM32F427 build and size check SKIPPED !!!!!!!!"; \
	fi

clean:
	rm -rf $(B)
