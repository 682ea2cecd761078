/* HAL of the STM32F427 target: SysTick 1 kHz, GM6020 motors on CAN1 (1 Mbit/s), MPU6500 on SPI5,
 * gripper servos on TIM4 PWM, Bluetooth SPP module on USART6 (interrupt-driven ring buffers), IWDG.
 *
 * GM6020 (DJI protocol, what is implemented):
 *   command  0x1FF: 8 data bytes, big-endian int16 per motor ID 1..4 (bytes 2(id-1), 2(id-1)+1), voltage
 *            -30000..30000 (= -24..24 V); 0x2FF the same for IDs 5..7. With BD_GM6020_CURRENT_MODE the
 *            frames are 0x1FE / 0x2FE, current -16384..16384 (= -3..3 A).
 *   feedback 0x204 + ID, every 1 ms: angle u16 0..8191 (bytes 0-1), speed int16 rpm (2-3),
 *            torque current int16 (4-5), temperature u8 deg C (6); all big-endian.
 *   Torque tau -> current i = tau / Kt; voltage mode adds the back-EMF: V = R i + Ke omega. */
#include <math.h>

#include "../firmware/hal.h"
#include "board.h"
#include "stm32f427.h"

#define BD_PI_F 3.14159265f
#define RING 1024u

static volatile uint32_t g_ms;
static volatile uint8_t g_rx[RING], g_tx[RING];
static volatile uint32_t g_rx_head, g_rx_tail, g_tx_head, g_tx_tail;
static uint8_t g_reset_cause;

typedef struct {
    int have;
    uint16_t last_raw;
    int32_t turns;
    float speed, temp;
    uint32_t last_ms;
} motor_fb_t;
static motor_fb_t g_mot[2];
static int g_imu_ok;

/* ------------------------------------------------------------------ clocks, start-up */

void bd_system_init(void)
{
    RCC_CR |= RCC_CR_HSEON;
    while (!(RCC_CR & RCC_CR_HSERDY)) {
    }
    RCC_APB1ENR |= RCC_APB1ENR_PWR;
    PWR_CR |= 3u << 14;                                      /* voltage scale 1 */
    FLASH_ACR = 5u | (1u << 8) | (1u << 9) | (1u << 10);     /* 5 wait states, prefetch, I/D cache */
    RCC_PLLCFGR = 6u | (168u << 6) | (0u << 16) | RCC_PLLCFGR_SRC_HSE | (7u << 24);
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
    }
    RCC_CFGR = (5u << 10) | (4u << 13) | 2u;                 /* APB1 /4, APB2 /2, SYSCLK = PLL */
    while (((RCC_CFGR >> 2) & 3u) != 2u) {
    }
}

void SysTick_Handler(void) { g_ms++; }

static void gpio_af(uint32_t port, uint32_t pin, uint32_t af)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (2u << (2 * pin));
    GPIO_OSPEEDR(port) |= 3u << (2 * pin);
    uint32_t hi = pin >= 8, sh = 4 * (pin & 7u);
    GPIO_AFR(port, hi) = (GPIO_AFR(port, hi) & ~(0xFu << sh)) | (af << sh);
}

static void gpio_out(uint32_t port, uint32_t pin)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (1u << (2 * pin));
}

/* ------------------------------------------------------------------ UART */

void USART6_IRQHandler(void)
{
    uint32_t sr = USART_SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t b = (uint8_t)USART_DR; /* reading DR also clears ORE */
        uint32_t next = (g_rx_head + 1) % RING;
        if (next != g_rx_tail) {
            g_rx[g_rx_head] = b;
            g_rx_head = next;
        }
    }
    if ((sr & USART_SR_TXE) && (USART_CR1 & USART_CR1_TXEIE)) {
        if (g_tx_tail != g_tx_head) {
            USART_DR = g_tx[g_tx_tail];
            g_tx_tail = (g_tx_tail + 1) % RING;
        } else {
            USART_CR1 &= ~USART_CR1_TXEIE;
        }
    }
}

size_t hal_uart_read(uint8_t *buf, size_t max)
{
    size_t n = 0;
    while (n < max && g_rx_tail != g_rx_head) {
        buf[n++] = g_rx[g_rx_tail];
        g_rx_tail = (g_rx_tail + 1) % RING;
    }
    return n;
}

size_t hal_uart_tx_room(void) { return (RING - 1u) - ((g_tx_head - g_tx_tail + RING) % RING); }

size_t hal_uart_write(const uint8_t *buf, size_t n)
{
    size_t k = 0;
    while (k < n && (g_tx_head + 1) % RING != g_tx_tail) {
        g_tx[g_tx_head] = buf[k++];
        g_tx_head = (g_tx_head + 1) % RING;
    }
    USART_CR1 |= USART_CR1_TXEIE;
    return k;
}

/* ------------------------------------------------------------------ CAN, GM6020 */

static void can_init(void)
{
    gpio_af(PORT_D, 0, 9);
    gpio_af(PORT_D, 1, 9);
    CAN_MCR = (CAN_MCR & ~CAN_MCR_SLEEP) | CAN_MCR_INRQ;
    while (!(CAN_MSR & CAN_MSR_INAK)) {
    }
    /* 42 MHz / 3 = 14 MHz time quanta; 1 + 10 + 3 = 14 tq -> 1 Mbit/s, sample point 78.6 % */
    CAN_BTR = (0u << 24) | ((3u - 1u) << 20) | ((10u - 1u) << 16) | (3u - 1u);
    CAN_MCR = CAN_MCR_ABOM | CAN_MCR_TXFP;
    while (CAN_MSR & CAN_MSR_INAK) {
    }
    CAN_FMR |= 1u; /* filter init: bank 0, 32-bit mask, accept all into FIFO 0 */
    CAN_FM1R &= ~1u;
    CAN_FS1R |= 1u;
    CAN_FFA1R &= ~1u;
    CAN_FR1(0) = 0;
    CAN_FR2(0) = 0;
    CAN_FA1R |= 1u;
    CAN_FMR &= ~1u;
}

static void can_send(uint32_t id, const uint8_t d[8])
{
    for (uint32_t m = 0; m < 3; m++) {
        if (CAN_TSR & (CAN_TSR_TME0 << m)) {
            CAN_TIR(m) = id << 21;
            CAN_TDTR(m) = 8u;
            CAN_TDLR(m) = d[0] | (uint32_t)d[1] << 8 | (uint32_t)d[2] << 16 | (uint32_t)d[3] << 24;
            CAN_TDHR(m) = d[4] | (uint32_t)d[5] << 8 | (uint32_t)d[6] << 16 | (uint32_t)d[7] << 24;
            CAN_TIR(m) |= CAN_TIR_TXRQ;
            return;
        }
    }
}

static void can_poll(void)
{
    while (CAN_RF0R & CAN_RF0R_FMP0) {
        uint32_t id = CAN_RI0R >> 21, lo = CAN_RDL0R, hi = CAN_RDH0R;
        CAN_RF0R |= CAN_RF0R_RFOM0;
        int k = id == 0x204u + BD_GM6020_ID_LEFT ? 0 : id == 0x204u + BD_GM6020_ID_RIGHT ? 1 : -1;
        if (k < 0) continue;
        uint8_t d[8] = {(uint8_t)lo, (uint8_t)(lo >> 8), (uint8_t)(lo >> 16), (uint8_t)(lo >> 24),
                        (uint8_t)hi, (uint8_t)(hi >> 8), (uint8_t)(hi >> 16), (uint8_t)(hi >> 24)};
        motor_fb_t *m = &g_mot[k];
        uint16_t raw = (uint16_t)((d[0] << 8 | d[1]) & 0x1FFF);
        if (m->have) { /* multi-turn unwrapping */
            int32_t delta = (int32_t)raw - (int32_t)m->last_raw;
            if (delta > 4096) m->turns--;
            if (delta < -4096) m->turns++;
        }
        m->last_raw = raw;
        m->have = 1;
        m->speed = (float)(int16_t)(d[2] << 8 | d[3]) * (2.0f * BD_PI_F / 60.0f);
        m->temp = (float)d[6];
        m->last_ms = g_ms;
    }
}

static float motor_phi(int k)
{
    const motor_fb_t *m = &g_mot[k];
    int32_t off = k == 0 ? BD_MOTOR_OFFSET_RAW_LEFT : BD_MOTOR_OFFSET_RAW_RIGHT;
    float dir = k == 0 ? BD_MOTOR_DIR_LEFT : BD_MOTOR_DIR_RIGHT;
    int32_t rel = (int32_t)m->last_raw - off;
    /* the first reading is placed within (-pi, pi] of the home angle, later ones unwrap continuously */
    if (rel > 4096) rel -= 8192;
    if (rel <= -4096) rel += 8192;
    float counts = (float)(rel + 8192 * m->turns);
    return BD_PI_F + dir * counts * (2.0f * BD_PI_F / 8192.0f);
}

static int16_t clamp16(float x, float lim)
{
    if (x > lim) x = lim;
    if (x < -lim) x = -lim;
    return (int16_t)lrintf(x);
}

static void motors_command(const float tau[2], int enable)
{
    uint8_t d[8] = {0};
    for (int k = 0; k < 2; k++) {
        float dir = k == 0 ? BD_MOTOR_DIR_LEFT : BD_MOTOR_DIR_RIGHT;
        float t = enable && isfinite(tau[k]) ? dir * tau[k] : 0.0f, i = t / BD_GM6020_KT;
#if BD_GM6020_CURRENT_MODE
        int16_t cmd = clamp16(i * (16384.0f / 3.0f), 16384.0f);
#else
        float v = enable ? BD_GM6020_R * i + BD_GM6020_KE * g_mot[k].speed : 0.0f;
        int16_t cmd = clamp16(v * (30000.0f / BD_GM6020_VSUPPLY), 30000.0f);
#endif
        int id = k == 0 ? BD_GM6020_ID_LEFT : BD_GM6020_ID_RIGHT, slot = (id - 1) % 4;
        d[2 * slot] = (uint8_t)((uint16_t)cmd >> 8);
        d[2 * slot + 1] = (uint8_t)cmd;
    }
#if BD_GM6020_CURRENT_MODE
    can_send(0x1FEu, d);
#else
    can_send(0x1FFu, d);
#endif
}

/* ------------------------------------------------------------------ IMU (MPU6500 on SPI5) */

static uint8_t spi_xfer(uint8_t b)
{
    while (!(SPI5_SR & SPI_SR_TXE)) {
    }
    *(volatile uint8_t *)&SPI5_DR = b;
    while (!(SPI5_SR & SPI_SR_RXNE)) {
    }
    return (uint8_t)SPI5_DR;
}

static void imu_select(int on) { GPIO_BSRR(PORT_F) = on ? (1u << (6 + 16)) : (1u << 6); }

static void imu_write(uint8_t reg, uint8_t v)
{
    imu_select(1);
    spi_xfer(reg & 0x7Fu);
    spi_xfer(v);
    imu_select(0);
}

static void imu_read(uint8_t reg, uint8_t *out, int n)
{
    imu_select(1);
    spi_xfer(reg | 0x80u);
    for (int i = 0; i < n; i++) out[i] = spi_xfer(0);
    imu_select(0);
}

static void delay_ms(uint32_t ms)
{
    uint32_t t0 = g_ms;
    while (g_ms - t0 < ms) {
    }
}

static void imu_init(void)
{
    gpio_af(PORT_F, 7, 5);
    gpio_af(PORT_F, 8, 5);
    gpio_af(PORT_F, 9, 5);
    gpio_out(PORT_F, 6);
    imu_select(0);
    /* master, mode 3, software NSS, f_PCLK / 128 (656 kHz) for configuration */
    SPI5_CR1 = (1u << 2) | (1u << 1) | (1u << 0) | (6u << 3) | (1u << 9) | (1u << 8) | (1u << 6);
    imu_write(0x6B, 0x80); /* PWR_MGMT_1: reset */
    delay_ms(100);
    imu_write(0x6B, 0x01); /* clock: PLL */
    imu_write(0x1A, 0x02); /* CONFIG: DLPF 92 Hz */
    imu_write(0x1B, 0x18); /* GYRO_CONFIG: +-2000 dps */
    imu_write(0x1C, 0x10); /* ACCEL_CONFIG: +-8 g */
    uint8_t who = 0;
    imu_read(0x75, &who, 1);
    g_imu_ok = who == 0x70;
    SPI5_CR1 = (SPI5_CR1 & ~(7u << 3)) | (3u << 3); /* f_PCLK / 16 (5.25 MHz) for data reads */
}

static void imu_sample(bd_sensors_t *s)
{
    uint8_t b[14];
    imu_read(0x3B, b, 14);
    float acc[3], gyr[3];
    for (int i = 0; i < 3; i++) {
        acc[i] = (float)(int16_t)(b[2 * i] << 8 | b[2 * i + 1]) * (8.0f * 9.81f / 32768.0f);
        gyr[i] = (float)(int16_t)(b[8 + 2 * i] << 8 | b[9 + 2 * i]) * (2000.0f / 32768.0f * BD_PI_F / 180.0f);
    }
    s->accel[0] = BD_IMU_ACC_X_SIGN * acc[BD_IMU_ACC_X_IDX];
    s->accel[1] = BD_IMU_ACC_Z_SIGN * acc[BD_IMU_ACC_Z_IDX];
    s->gyro = BD_IMU_GYRO_SIGN * gyr[BD_IMU_GYRO_IDX];
}

/* ------------------------------------------------------------------ PWM */

static void pwm_init(void)
{
    gpio_af(PORT_D, 12, 2);
    gpio_af(PORT_D, 13, 2);
    TIM4_PSC = 2u * BD_APB1_HZ / 1000000u - 1u; /* timer clock 84 MHz -> 1 MHz */
    TIM4_ARR = 20000u - 1u;                     /* 50 Hz */
    TIM4_CCMR1 = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    TIM4_CCR1 = BD_SERVO_CLOSED_US; /* closed from the first pulse: a reset never opens a gripper */
    TIM4_CCR2 = BD_SERVO_CLOSED_US;
    TIM4_CCER = (1u << 0) | (1u << 4);
    TIM4_EGR = 1u;
    TIM4_CR1 = (1u << 7) | 1u;
}

/* ------------------------------------------------------------------ HAL API */

int hal_init(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    uint32_t csr = RCC_CSR;
    g_reset_cause = (csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF)) ? BD_RESET_WATCHDOG
                    : (csr & RCC_CSR_SFTRSTF)                     ? BD_RESET_SOFTWARE
                    : (csr & RCC_CSR_PORRSTF)                     ? BD_RESET_POWER_ON
                    : (csr & RCC_CSR_PINRSTF)                     ? BD_RESET_PIN
                                                                  : BD_RESET_POWER_ON;
    RCC_CSR |= RCC_CSR_RMVF;
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOD | RCC_AHB1ENR_GPIOF | RCC_AHB1ENR_GPIOG;
    RCC_APB1ENR |= RCC_APB1ENR_TIM4 | RCC_APB1ENR_CAN1;
    RCC_APB2ENR |= RCC_APB2ENR_USART6 | RCC_APB2ENR_SPI5;
    pwm_init();
    SYST_RVR = BD_SYSCLK_HZ / 1000u - 1u;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* core clock, interrupt, enable */
    /* watchdog: LSI 32 kHz / 4, reload 400 -> 50 ms */
    IWDG_KR = 0x5555u;
    IWDG_PR = 0u;
    IWDG_RLR = 400u;
    IWDG_KR = 0xCCCCu;
    can_init();
    imu_init();
    gpio_af(PORT_G, 14, 8);
    gpio_af(PORT_G, 9, 8);
    /* 84 MHz / (16 * 115200) = 45.5729: mantissa 45, fraction 9/16 */
    USART_BRR = (BD_APB2_HZ + BD_UART_BAUD / 2u) / BD_UART_BAUD;
    USART_CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    NVIC_IPR8(USART6_IRQn) = 0x40;
    NVIC_ISER(USART6_IRQn / 32u) = 1u << (USART6_IRQn % 32u);
    return 0;
}

uint8_t hal_reset_cause(void) { return g_reset_cause; }

int hal_wait_tick(bd_sensors_t *s, int *reset)
{
    static uint32_t last;
    *reset = 0;
    while (g_ms == last) can_poll();
    last = g_ms;
    can_poll();
    s->tick = last;
    s->status = g_imu_ok ? 0u : BD_SENSOR_IMU_FAIL;
    for (int k = 0; k < 2; k++) {
        s->motor_angle[k] = motor_phi(k);
        s->motor_speed[k] = (k == 0 ? BD_MOTOR_DIR_LEFT : BD_MOTOR_DIR_RIGHT) * g_mot[k].speed;
        s->motor_temp[k] = g_mot[k].temp;
        if (!g_mot[k].have || last - g_mot[k].last_ms > BD_GM6020_FEEDBACK_TIMEOUT_MS)
            s->status |= k == 0 ? BD_SENSOR_MOTOR_TIMEOUT_L : BD_SENSOR_MOTOR_TIMEOUT_R;
    }
    if (g_imu_ok) imu_sample(s);
    return 0;
}

void hal_write_actuators(const bd_actuators_t *a)
{
    motors_command(a->motor_torque, a->motor_enable);
    TIM4_CCR1 = a->gripper_close[0] ? BD_SERVO_CLOSED_US : BD_SERVO_OPEN_US;
    TIM4_CCR2 = a->gripper_close[1] ? BD_SERVO_CLOSED_US : BD_SERVO_OPEN_US;
}

void hal_watchdog_kick(void) { IWDG_KR = 0xAAAAu; }
