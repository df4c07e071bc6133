// mux: the two CD4051 multiplexers (trigger fan-out, echo fan-in) on shared select lines.
// A channel is enabled only while it is measured; otherwise both muxes are inhibited.
#pragma once
#include <stdint.h>

void mux_enable(uint8_t channel);  // inhibit both, set A/B, then release both INH
void mux_disable(void);            // inhibit both
