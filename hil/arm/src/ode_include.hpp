// ODE's headers, with the project's strict warnings relaxed for them only.
#pragma once

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpedantic"
#pragma GCC diagnostic ignored "-Wshadow"
#pragma GCC diagnostic ignored "-Wconversion"
#pragma GCC diagnostic ignored "-Wunused-parameter"
#include <ode/ode.h>
#pragma GCC diagnostic pop

#if !defined(dDOUBLE)
#error "lancio_sim_arm needs ODE built in double precision (dDOUBLE)"
#endif
