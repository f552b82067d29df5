/* One entry point measured bare-metal (`ccik bench embedded`): the stack its first call uses
 * (stack painting), then the SysTick ticks of BENCH_N calls and of a calibration loop of a known
 * instruction count. BENCH_SETUP, BENCH_CALL and BENCH_DATA come from the command line / the
 * generated bench_entry.h. With BENCH_SET_N, each of a set of inputs is then measured alone too:
 * BENCH_SET_CALL(k) is call k (its ticks and stack), BENCH_SET_REPORT(k) prints its outcome. */
#include <stdint.h>
#include "bench_entry.h"

void bench_puts(const char *s);
void bench_put_u(const char *label, uint32_t v);
void bench_timer_start(void);
uint32_t bench_timer_ticks(void);
extern uint32_t _stack_bottom;

#define PAINT 0xC5A5C5A5u
#define CALIB_LOOPS 100000u /* x 2 instructions (subs, bne) */

__attribute__((noinline)) static void paint(void)
{
  uint32_t *p = &_stack_bottom, *sp;
  __asm volatile("mov %0, sp" : "=r"(sp));
  while (p < sp - 32) *p++ = PAINT;
}

static uint32_t stack_used(const uint32_t *sp_ref)
{
  const uint32_t *p = &_stack_bottom;
  while (p < sp_ref && *p == PAINT) ++p;
  return (uint32_t)((const char *)sp_ref - (const char *)p);
}

int main(void)
{
  uint32_t *sp, t0, t1, n = CALIB_LOOPS, i;
  int rc;
  BENCH_DATA
  BENCH_SETUP
  paint();
  __asm volatile("mov %0, sp" : "=r"(sp));
  rc = BENCH_CALL;
  bench_put_u("stack ", stack_used(sp));
  bench_put_u("rc ", (uint32_t)rc);
#ifdef BENCH_REPORT
  BENCH_REPORT
#endif
  bench_timer_start();
  t0 = bench_timer_ticks();
  __asm volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n) : : "cc");
  t1 = bench_timer_ticks();
  bench_put_u("calib_ticks ", t1 - t0);
  bench_put_u("calib_insns ", 2u * CALIB_LOOPS);
  t0 = bench_timer_ticks();
  for (i = 0; i < BENCH_N; ++i) {
    rc = BENCH_CALL;
    __asm volatile("" : : : "memory");
  }
  t1 = bench_timer_ticks();
  bench_put_u("ticks ", t1 - t0);
  bench_put_u("calls ", BENCH_N);
  bench_put_u("rc_last ", (uint32_t)rc);
#ifdef BENCH_SET_N
  for (i = 0; i < BENCH_SET_N; ++i) {
    paint();
    __asm volatile("mov %0, sp" : "=r"(sp));
    t0 = bench_timer_ticks();
    rc = BENCH_SET_CALL(i);
    t1 = bench_timer_ticks();
    bench_put_u("set_ticks ", t1 - t0);
    bench_put_u("set_stack ", stack_used(sp));
    bench_put_u("set_rc ", (uint32_t)rc);
    BENCH_SET_REPORT(i)
  }
#endif
  return 0;
}
