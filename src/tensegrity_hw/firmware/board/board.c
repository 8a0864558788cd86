/* STM32F405RG / F407 board layer; pin map in docs/firmware.md. */
#include "board.h"

#include "../core/actuator.h"
#include "stm32f4.h"
#ifdef BOARD_EMU
#include "../core/plant_sim.h"
#endif

#ifndef HSE_HZ
#define HSE_HZ 8000000u /* the board's crystal; PLL M = HSE in MHz */
#endif

volatile uint32_t board_tick;
volatile uint32_t board_rx_overruns, board_rx_dropped, board_tx_dropped;
static volatile uint32_t ms_count;

/* ---- rings: single producer, single consumer, power-of-two sizes ----------------------- */
#define RX_SIZE 512u
#define TX_SIZE 1024u
#define DBG_SIZE 512u
static uint8_t rx_buf[RX_SIZE];
static uint32_t rx_stamp[RX_SIZE];
static volatile uint32_t rx_head, rx_tail;
static uint8_t tx_buf[TX_SIZE];
static volatile uint32_t tx_head, tx_tail;
static uint8_t dbg_buf[DBG_SIZE];
static volatile uint32_t dbg_head, dbg_tail;

/* ---- clocks ------------------------------------------------------------------------------ */
static void clock_init(void) {
#ifndef BOARD_EMU
    /* HSE -> PLL: VCO = HSE / M * 336 = 336 MHz, SYSCLK = VCO / 2 = 168 MHz, 48 MHz on Q = 7;
     * AHB /1, APB1 /4 (42 MHz, timers 84 MHz), APB2 /2 (84 MHz). Bounded waits: a board whose
     * crystal does not start keeps running on the 16 MHz HSI (and its UART baud is wrong,
     * which the host sees as a dead link). */
    RCC_CR |= RCC_CR_HSEON;
    for (uint32_t n = 0; !(RCC_CR & RCC_CR_HSERDY); n++) {
        if (n > 1000000u) return;
    }
    FLASH_ACR = (1u << 8) | (1u << 9) | (1u << 10) | 5u; /* prefetch, I/D cache, 5 WS */
    RCC_CFGR = (5u << 10) | (4u << 13);                  /* PPRE1 /4, PPRE2 /2 */
    RCC_PLLCFGR = (HSE_HZ / 1000000u) | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24);
    RCC_CR |= RCC_CR_PLLON;
    for (uint32_t n = 0; !(RCC_CR & RCC_CR_PLLRDY); n++) {
        if (n > 1000000u) return;
    }
    RCC_CFGR = (RCC_CFGR & ~3u) | 2u; /* SYSCLK = PLL */
    for (uint32_t n = 0; ((RCC_CFGR >> 2) & 3u) != 2u; n++) {
        if (n > 1000000u) return;
    }
#endif
}

/* ---- GPIO -------------------------------------------------------------------------------- */
static void pin_af(uint32_t port, int pin, uint32_t af) {
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (2u << (2 * pin));
    GPIO_OSPEEDR(port) |= 2u << (2 * pin);
    GPIO_AFR(port, pin / 8) = (GPIO_AFR(port, pin / 8) & ~(15u << (4 * (pin % 8)))) |
                              (af << (4 * (pin % 8)));
}
static void pin_analog(uint32_t port, int pin) { GPIO_MODER(port) |= 3u << (2 * pin); }
static void pin_input_pullup(uint32_t port, int pin) {
    GPIO_MODER(port) &= ~(3u << (2 * pin));
    GPIO_PUPDR(port) = (GPIO_PUPDR(port) & ~(3u << (2 * pin))) | (1u << (2 * pin));
}

/* ---- PWM: A1 TIM5_CH1 PA0, A2 TIM5_CH2 PA1, A3 TIM2_CH1 PA5, A4 TIM2_CH2 PB3,
 *           A5 TIM2_CH3 PB10, A6 TIM2_CH4 PB11; 50 Hz, 1-2 ms pulses ------------------------ */
static const struct {
    uint32_t tim;
    uint32_t ch;
} pwm_out[6] = {{TIM5_BASE, 1}, {TIM5_BASE, 2}, {TIM2_BASE, 1},
                {TIM2_BASE, 2}, {TIM2_BASE, 3}, {TIM2_BASE, 4}};
static uint32_t pulses[6];

static void pwm_timer_init(uint32_t tim) {
    TIM_PSC(tim) = 0;                   /* 84 MHz counter */
    TIM_ARR(tim) = ACT_PWM_PERIOD - 1u; /* 20 ms */
    /* PWM mode 1 with preload on all four channels: a new pulse starts with the next frame */
    TIM_CCMR1(tim) = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    TIM_CCMR2(tim) = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    TIM_CR1(tim) = 1u << 7; /* ARPE */
}

static void pwm_init(void) {
    pin_af(GPIOA_BASE, 0, 2);
    pin_af(GPIOA_BASE, 1, 2);
    pin_af(GPIOA_BASE, 5, 1);
    pin_af(GPIOB_BASE, 3, 1);
    pin_af(GPIOB_BASE, 10, 1);
    pin_af(GPIOB_BASE, 11, 1);
    pwm_timer_init(TIM2_BASE);
    pwm_timer_init(TIM5_BASE);
}

/* Outputs on, first pulses at ``setpoint_nm`` (where the actuators were measured at boot:
 * nothing moves before a command). */
void board_pwm_start(const int32_t setpoint_nm[6]) {
    board_pwm_write(setpoint_nm);
    TIM_CCER(TIM2_BASE) = (1u << 0) | (1u << 4) | (1u << 8) | (1u << 12);
    TIM_CCER(TIM5_BASE) = (1u << 0) | (1u << 4);
    TIM_EGR(TIM2_BASE) = 1u; /* load PSC, ARR, CCRs */
    TIM_EGR(TIM5_BASE) = 1u;
    TIM_CR1(TIM2_BASE) |= 1u; /* CEN */
    TIM_CR1(TIM5_BASE) |= 1u;
}

void board_pwm_write(const int32_t setpoint_nm[6]) {
    for (int i = 0; i < 6; i++) {
        pulses[i] = act_nm_to_pulse(setpoint_nm[i]);
        TIM_CCR(pwm_out[i].tim, pwm_out[i].ch) = pulses[i];
    }
}

/* ---- inputs ------------------------------------------------------------------------------ */
#ifdef BOARD_EMU
static plant_t plant;
static uint64_t plant_us;

void board_read_inputs(int32_t meas_nm[6], uint16_t *battery_mv, bool *estop_pressed) {
    uint64_t now = board_now_us();
    plant_advance(&plant, pulses, (uint32_t)(now - plant_us));
    plant_us = now;
    for (int i = 0; i < 6; i++) meas_nm[i] = plant.pos_nm[i];
    *battery_mv = plant.battery_mv;
    *estop_pressed = false;
}

static void inputs_start(void) {
    plant_init(&plant, 200000000, 7400);
    plant_us = board_now_us();
}
#else
/* Feedback potentiometers on PC0..PC5 = ADC123_IN10..IN15 (A1..A6), the battery through a
 * 20k/10k divider on PB0 = ADC12_IN8, ESTOP on PB12 (pull-up; an NC switch to GND: pressed
 * or a broken wire reads high). Calibration: ADC counts at 156 mm and at 256 mm. */
#ifndef FEEDBACK_NONE
static const uint16_t cal_min[6] = {0, 0, 0, 0, 0, 0};
static const uint16_t cal_max[6] = {4095, 4095, 4095, 4095, 4095, 4095};
#endif

static uint16_t adc_read(uint32_t channel) {
    ADC_SQR3 = channel;
    ADC_SR = 0;
    ADC_CR2 |= 1u << 30; /* SWSTART */
    for (uint32_t n = 0; !(ADC_SR & 2u); n++) {
        if (n > 10000u) return 0; /* reads as a sensor failure */
    }
    return (uint16_t)ADC_DR;
}

void board_read_inputs(int32_t meas_nm[6], uint16_t *battery_mv, bool *estop_pressed) {
    for (int i = 0; i < 6; i++) {
#ifdef FEEDBACK_NONE /* actuators without a feedback output: report the commanded pulse */
        meas_nm[i] = act_pulse_to_nm(pulses[i]);
#else
        meas_nm[i] = act_adc_to_nm(adc_read(10u + (uint32_t)i), cal_min[i], cal_max[i]);
#endif
    }
    *battery_mv = (uint16_t)((uint32_t)adc_read(8) * 3300u * 3u / 4095u);
    *estop_pressed = (GPIO_IDR(GPIOB_BASE) >> 12) & 1u;
}

static void inputs_start(void) {}
#endif

/* The same pins and ADC set-up in both builds (the emulator build only reads the plant). */
static void inputs_init(void) {
    for (int pin = 0; pin < 6; pin++) pin_analog(GPIOC_BASE, pin);
    pin_analog(GPIOB_BASE, 0);
    pin_input_pullup(GPIOB_BASE, 12);
    ADC_CCR = 1u << 16;                          /* ADCCLK = PCLK2 / 4 = 21 MHz */
    ADC_SMPR1 = 0x24924u;                        /* IN10..15: 84 cycles */
    ADC_SMPR2 = 4u << 24;                        /* IN8: 84 cycles */
    ADC_SQR1 = 0;                                /* one conversion */
    ADC_CR2 = 1u;                                /* ADON */
    inputs_start();
}

/* ---- UARTs: USART1 PA9/PA10 = the Bluetooth module, USART2 PA2/PA3 = debug console ------ */
static void uart_init(uint32_t base, uint32_t brr, bool rx) {
    USART_BRR(base) = brr;
    USART_CR1(base) = USART_CR1_UE | USART_CR1_TE | (rx ? USART_CR1_RE | USART_CR1_RXNEIE : 0);
}

void USART1_IRQHandler(void) {
    uint32_t sr = USART_SR(USART1_BASE);
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t b = (uint8_t)USART_DR(USART1_BASE); /* SR then DR: clears ORE too */
        if (sr & USART_SR_ORE) board_rx_overruns++;
        uint32_t h = rx_head;
        if (h - rx_tail < RX_SIZE) {
            rx_buf[h % RX_SIZE] = b;
            rx_stamp[h % RX_SIZE] = board_cycles();
            rx_head = h + 1;
        } else {
            board_rx_dropped++;
        }
    }
    if ((USART_CR1(USART1_BASE) & USART_CR1_TXEIE) && (USART_SR(USART1_BASE) & USART_SR_TXE)) {
        if (tx_tail != tx_head) {
            USART_DR(USART1_BASE) = tx_buf[tx_tail % TX_SIZE];
            tx_tail = tx_tail + 1;
        } else {
            USART_CR1(USART1_BASE) &= ~USART_CR1_TXEIE;
        }
    }
}

void USART2_IRQHandler(void) {
    if ((USART_CR1(USART2_BASE) & USART_CR1_TXEIE) && (USART_SR(USART2_BASE) & USART_SR_TXE)) {
        if (dbg_tail != dbg_head) {
            USART_DR(USART2_BASE) = dbg_buf[dbg_tail % DBG_SIZE];
            dbg_tail = dbg_tail + 1;
        } else {
            USART_CR1(USART2_BASE) &= ~USART_CR1_TXEIE;
        }
    }
}

/* Moves queued bytes into the UARTs while they take them (TXE), interrupts off. On the
 * board the TXE interrupt does this and a call here moves at most one byte per UART; QEMU
 * 7.2's USART model raises no TXE interrupt but takes every byte at once, so the main loop
 * calls this before it sleeps. */
void board_tx_pump(void) {
    cpu_irq_off();
    while (tx_tail != tx_head && (USART_SR(USART1_BASE) & USART_SR_TXE)) {
        USART_DR(USART1_BASE) = tx_buf[tx_tail % TX_SIZE];
        tx_tail = tx_tail + 1;
    }
    while (dbg_tail != dbg_head && (USART_SR(USART2_BASE) & USART_SR_TXE)) {
        USART_DR(USART2_BASE) = dbg_buf[dbg_tail % DBG_SIZE];
        dbg_tail = dbg_tail + 1;
    }
    cpu_irq_on();
}

bool board_rx_pending(void) { return rx_head != rx_tail; }

bool board_rx_pop(uint8_t *byte, uint32_t *stamp) {
    uint32_t t = rx_tail;
    if (t == rx_head) return false;
    *byte = rx_buf[t % RX_SIZE];
    *stamp = rx_stamp[t % RX_SIZE];
    rx_tail = t + 1;
    return true;
}

bool board_tx(const uint8_t *data, size_t n) {
    uint32_t h = tx_head;
    if (TX_SIZE - (h - tx_tail) < n) {
        board_tx_dropped++;
        return false;
    }
    for (size_t i = 0; i < n; i++) tx_buf[(h + i) % TX_SIZE] = data[i];
    tx_head = h + (uint32_t)n;
    cpu_irq_off();
    USART_CR1(USART1_BASE) |= USART_CR1_TXEIE;
    cpu_irq_on();
    return true;
}

void board_debug(const char *text) {
    uint32_t h = dbg_head;
    for (; *text && h - dbg_tail < DBG_SIZE; text++) dbg_buf[h++ % DBG_SIZE] = (uint8_t)*text;
    dbg_head = h;
    cpu_irq_off();
    USART_CR1(USART2_BASE) |= USART_CR1_TXEIE;
    cpu_irq_on();
}

/* ---- time base: SysTick at 1 kHz from the 168 MHz core clock ---------------------------- */
#define SYST_RELOAD (BOARD_SYSCLK_HZ / 1000u - 1u)

void SysTick_Handler(void) {
    ms_count = ms_count + 1;
    board_tick = 1;
}

/* (ms, cycles into the ms) read consistently: a wrap whose interrupt is still pending
 * counts as the next millisecond. */
static void now_parts(uint32_t *ms, uint32_t *sub) {
    uint32_t m, v, pend;
    do {
        m = ms_count;
        v = SYST_CVR;
        pend = SCB_ICSR & SCB_ICSR_PENDSTSET;
    } while (m != ms_count);
    if (pend && v > SYST_RELOAD / 2) m++;
    *ms = m;
    *sub = SYST_RELOAD - v;
}

uint32_t board_cycles(void) {
    uint32_t ms, sub;
    now_parts(&ms, &sub);
    return ms * (SYST_RELOAD + 1u) + sub;
}

uint64_t board_now_us(void) {
    uint32_t ms, sub;
    now_parts(&ms, &sub);
    return (uint64_t)ms * 1000u + sub / BOARD_CYCLES_PER_US;
}

/* ---- hardware watchdog: IWDG on the 32 kHz LSI, /32, 100 counts = ~100 ms ------------- */
static void watchdog_init(void) {
    IWDG_KR = 0x5555u;
    IWDG_PR = 3u;
    IWDG_RLR = 100u;
    IWDG_KR = 0xCCCCu;
}

void board_watchdog_kick(void) { IWDG_KR = 0xAAAAu; }

void board_init(void) {
    clock_init();
    RCC_AHB1ENR |= 7u;                      /* GPIOA, B, C */
    RCC_APB1ENR |= (1u << 0) | (1u << 3) | (1u << 17); /* TIM2, TIM5, USART2 */
    RCC_APB2ENR |= (1u << 4) | (1u << 8);   /* USART1, ADC1 */
    SYST_RVR = SYST_RELOAD;
    SYST_CVR = 0;
    SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu) | (0u << 24); /* SysTick: the highest priority */
    SYST_CSR = 7u;                          /* core clock, interrupt, enable */
    pin_af(GPIOA_BASE, 9, 7);
    pin_af(GPIOA_BASE, 10, 7);
    pin_af(GPIOA_BASE, 2, 7);
    pin_af(GPIOA_BASE, 3, 7);
    /* 115200 Bd, oversampling 16: BRR = f_pclk / baud (USART1 on APB2 84 MHz, USART2 on
     * APB1 42 MHz) */
    uart_init(USART1_BASE, (84000000u + 57600u) / 115200u, true);
    uart_init(USART2_BASE, (42000000u + 57600u) / 115200u, false);
    irq_priority(IRQ_USART1, 1);
    irq_priority(IRQ_USART2, 2);
    irq_enable(IRQ_USART1);
    irq_enable(IRQ_USART2);
    inputs_init();
    pwm_init();
    watchdog_init();
}
