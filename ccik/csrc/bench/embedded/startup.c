/* Bare-metal start-up and measurement helpers for `ccik bench embedded` on qemu mps2-an386:
 * vector table, .data/.bss set-up, FPU enable, SysTick (processor clock) with a wrap counter,
 * semihosting output and exit. No C library beyond what libm and memset/memcpy need. */
#include <stdint.h>

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;
int main(void);
void reset_handler(void);
void systick_handler(void);
static void default_handler(void) { for (;;) {} }

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))&_stack_top, reset_handler, default_handler, default_handler, default_handler,
    default_handler, default_handler, 0, 0, 0, 0, default_handler, default_handler, 0, default_handler,
    systick_handler};

static uint32_t semihost(uint32_t op, const void *arg)
{
  register uint32_t r0 __asm("r0") = op;
  register const void *r1 __asm("r1") = arg;
  __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void bench_exit(int code)
{
  static uint32_t block[2];
  block[0] = 0x20026u; /* ADP_Stopped_ApplicationExit */
  block[1] = (uint32_t)code;
  semihost(0x20u, block); /* SYS_EXIT with a status (semihosting 2.0 extended form) */
  for (;;) {}
}

void bench_puts(const char *s) { semihost(0x04u, s); } /* SYS_WRITE0 */

void bench_put_u(const char *label, uint32_t v)
{
  char buf[64];
  int n = 0, k;
  char digits[12];
  int nd = 0;
  while (label[n] && n < 40) { buf[n] = label[n]; ++n; }
  do { digits[nd++] = (char)('0' + v % 10u); v /= 10u; } while (v && nd < 11);
  for (k = nd - 1; k >= 0; --k) buf[n++] = digits[k];
  buf[n++] = '\n';
  buf[n] = 0;
  bench_puts(buf);
}

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define CPACR (*(volatile uint32_t *)0xE000ED88u)
static volatile uint32_t systick_wraps;
void systick_handler(void) { ++systick_wraps; }

void bench_timer_start(void)
{
  SYST_CSR = 0;
  SYST_RVR = 0xFFFFFFu;
  SYST_CVR = 0;
  systick_wraps = 0;
  SYST_CSR = 7u; /* enable, interrupt on wrap, processor clock */
  while (SYST_CVR == 0) {} /* the first tick loads 0xFFFFFF */
  systick_wraps = 0;
}

/* SysTick ticks since bench_timer_start (it counts down from 0xFFFFFF, then wraps). */
uint32_t bench_timer_ticks(void)
{
  uint32_t w1, v, w2;
  do {
    w1 = systick_wraps;
    v = SYST_CVR;
    w2 = systick_wraps;
  } while (w1 != w2);
  /* at v == 0 the wrap may already be counted: count it as 0x1000000 - 1 ticks into the period */
  return v == 0 ? w1 * 0x1000000u - 1u : w1 * 0x1000000u + (0xFFFFFFu - v);
}

void reset_handler(void)
{
  uint32_t *src = &_data_load, *dst = &_data_start;
  CPACR |= 0xFu << 20; /* CP10, CP11: full access to the FPU */
  __asm volatile("dsb\n isb");
  while (dst < &_data_end) *dst++ = *src++;
  for (dst = &_bss_start; dst < &_bss_end;) *dst++ = 0;
  bench_exit(main());
}
