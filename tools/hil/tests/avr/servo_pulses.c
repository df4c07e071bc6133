/* servo_pulses.c: rig test program. Pulses the four servo pins one after another every 20 ms with fixed
 * widths (interrupts off, cycle-exact busy waits): 1500, 1200, 1800, 2600 us (the last is above the limit). */
#define __DELAY_BACKWARD_COMPATIBLE__
#include <util/delay.h>
#include <avr/interrupt.h>
#include "testlib.h"

#define PULSE(pin, us) do { HIGH(pin); _delay_us(us); LOW(pin); } while (0)

int main(void)
{
	cli();
	uart_init();
	put_s("servo_pulses\n");
	OUT(SERVO0_PIN); OUT(SERVO1_PIN); OUT(SERVO2_PIN); OUT(SERVO3_PIN);
	for (;;) {
		/* 20 ms frame: Timer1 at /8 (0.5 us) paces the frames so the period is exact */
		TCCR1A = 0;
		TCCR1B = _BV(CS11);
		TCNT1 = 0;
		PULSE(SERVO0_PIN, 1500);
		PULSE(SERVO1_PIN, 1200);
		PULSE(SERVO2_PIN, 1800);
		PULSE(SERVO3_PIN, 2600);
		while (TCNT1 < 40000)
			;
	}
}
