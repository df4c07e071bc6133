// mux: see mux.h.
#include "mux.h"
#include "hal.h"

void mux_enable(uint8_t channel) {
  // NOTE: select lines change only while both muxes are inhibited, so no other sensor sees an edge.
  mux_disable();
  hal_write(HAL_SEL_A, (channel & 1) != 0);
  hal_write(HAL_SEL_B, (channel & 2) != 0);
  hal_write(HAL_TRIG_INH, false);
  hal_write(HAL_ECHO_INH, false);
}

void mux_disable(void) {
  hal_write(HAL_TRIG_INH, true);
  hal_write(HAL_ECHO_INH, true);
}
