/* Petal onboard harness (MPS2-AN386, Cortex-M4F): the per-robot step of `petal generate
 * --onboard` on the target. For every test vector and every listed robot: an empty inbox
 * (<prefix>_robot_init), the radio packets the host computed of the robot's teammates unpacked
 * and received (<prefix>_msg_unpack, <prefix>_robot_receive), one step on the robot's own
 * measurement, and its outgoing packet (<prefix>_msg_pack). Values travel as IEEE-754 bit
 * patterns in hex, so the host comparison is exact.
 *
 * Output lines: "CALIB loops ticks", "SIZE robot msg inbox" (bytes of the state, the message
 * struct and the state's inbox: heard, stamp, p, v), then per (vector, robot) "R k robot rc step_ticks inbox_ticks U0 U1 packet..." (the
 * SysTick ticks of the step and of the inbox's receives, U as bits, the 23-byte packet as one
 * uint per byte), "STACK step_bytes", "END". */
#include <stdint.h>

#include "harness_io.h"
#include "petal_robot_target.h"

static PETAL_ROBOT_STATE robot;   /* static: the state's RAM is sizeof, reported apart */

int main(void) {
  PETAL_ROBOT_MSG msg, out;
  unsigned char wire[PETAL_ROBOT_WIRE];
  float t, X[2], Xdot[2], theta, thetadot, U[2];
  petal_line line;
  uint32_t k, r, j, worst_stack = 0, start, stop, inbox, *top, sp, used;
  int rc, number;

  petal_line_start(&line);
  petal_line_text(&line, "PETAL-ROBOT-TARGET 1\n");
  petal_line_flush(&line);
  petal_ticks_start(&line, PETAL_ROBOT_CALIBRATION);
  petal_line_text(&line, "SIZE ");
  petal_line_uint(&line, (uint32_t)sizeof robot);
  petal_line_uint(&line, (uint32_t)sizeof msg);
  petal_line_uint(&line, (uint32_t)(sizeof robot.heard + sizeof robot.stamp + sizeof robot.p +
                                    sizeof robot.v));
  petal_line_text(&line, "\n");
  petal_line_flush(&line);

  for (k = 0; k < PETAL_ROBOT_N_VECTORS; ++k) {
    for (r = 0; r < PETAL_ROBOT_N_STEPPED; ++r) {
      const uint32_t *own = petal_robot_own[k][r];
      number = petal_robot_numbers[r];
      rc = PETAL_ROBOT_INIT(&robot, number);
      start = petal_ticks_now();
      for (j = 0; j < PETAL_ROBOT_N; ++j) {
        if ((int)j + 1 == number) continue;
        PETAL_ROBOT_UNPACK(petal_robot_packets[k][j], &msg);
        rc |= PETAL_ROBOT_RECEIVE(&robot, &msg);
      }
      stop = petal_ticks_now();
      inbox = petal_ticks_elapsed(start, stop);
      petal_unpack_floats(own, &t, 1);
      petal_unpack_floats(own + 1, X, 2);
      petal_unpack_floats(own + 3, Xdot, 2);
      petal_unpack_floats(own + 5, &theta, 1);
      petal_unpack_floats(own + 6, &thetadot, 1);
      for (j = 0; j < PETAL_ROBOT_WIRE; ++j) wire[j] = 0u;
      PETAL_ROBOT_UNPACK(wire, &out);   /* a failed step writes no message */
      top = petal_paint_stack();
      sp = petal_stack_pointer();
      start = petal_ticks_now();
      U[0] = U[1] = 0.0f;
      rc = rc != 0 ? -1 : PETAL_ROBOT_STEP(&robot, t, X, Xdot, theta, thetadot, U, &out);
      stop = petal_ticks_now();
      used = petal_stack_used(top, sp);
      if (used > worst_stack) worst_stack = used;
      PETAL_ROBOT_PACK(&out, wire);
      petal_line_text(&line, "R ");
      petal_line_uint(&line, k);
      petal_line_uint(&line, (uint32_t)number);
      petal_line_uint(&line, (uint32_t)rc);
      petal_line_uint(&line, petal_ticks_elapsed(start, stop));
      petal_line_uint(&line, inbox);
      petal_line_floats(&line, U, 2);
      for (j = 0; j < PETAL_ROBOT_WIRE; ++j) petal_line_uint(&line, wire[j]);
      petal_line_text(&line, "\n");
      petal_line_flush(&line);
    }
  }
  petal_line_text(&line, "STACK ");
  petal_line_uint(&line, worst_stack);
  petal_line_text(&line, "\nEND\n");
  petal_line_flush(&line);
  return 0;
}
