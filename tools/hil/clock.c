/* clock.c: simulated time that stays monotonic across AVR resets (avr_reset zeroes avr->cycle). */
#include "rig.h"
#include <time.h>

static uint64_t cycle_base;

uint64_t clock_cycles(void)
{
	return cycle_base + g_avr->cycle;
}

uint64_t clock_us(void)
{
	return clock_cycles() / CYCLES_PER_US;
}

void clock_note_reset(void)
{
	/* avr_reset calls avr->reset before it zeroes avr->cycle: bank the count here */
	cycle_base += g_avr->cycle;
}

uint64_t wall_us(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}
