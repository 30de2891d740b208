// Host build of the firmware: g++ -I firmware/host -x c++ firmware/skinps_led/skinps_led.ino firmware/host/main.cpp
// Serial is stdin/stdout (connect them to a pty). Environment: SKINPS_ADC = thermistor ADC reading (default 512,
// about 25 C). Each pin change of the trigger pin is logged to stderr as "TRIGGER <0|1> <leds>" (and
// "TRIGGER_US <0|1> <micros>"), each change of a die pin as "DIE <pin> <0|1> <micros>". SKINPS_CLOCK_STEP_US: see
// nowUs().
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#include "Arduino.h"

HostSerial Serial;
static uint8_t pinLevel[32];
static int pending = -1;

// SKINPS_CLOCK_STEP_US=N: a virtual clock advancing N us per reading (and by each delay), so that a test of the
// firmware's timing (MULTI's dimming) does not depend on how busy the host is.
static const char *CLOCK_STEP = getenv("SKINPS_CLOCK_STEP_US");
static unsigned long long virtualUs = 0;
static unsigned long long nowUs() {
  if (CLOCK_STEP) return virtualUs += (unsigned long long)atoll(CLOCK_STEP);
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (unsigned long long)ts.tv_sec * 1000000ULL + ts.tv_nsec / 1000;
}
static const unsigned long long START = nowUs();

void pinMode(uint8_t, uint8_t) {}
void digitalWrite(uint8_t pin, uint8_t level) {
  if (pin >= 2 && pin <= A3 && pinLevel[pin & 31] != level)  // die pin changes, timed (MULTI's dimming)
    fprintf(stderr, "DIE %d %d %lu\n", pin, level, micros());
  if (pin == A4) fprintf(stderr, "TRIGGER_US %d %lu\n", level, micros());
  pinLevel[pin & 31] = level;
  if (pin == A4) {
    fprintf(stderr, "TRIGGER %d", level);
    for (int p = 2; p <= A3; p++) if (pinLevel[p]) fprintf(stderr, " %d", p);
    fprintf(stderr, "\n");
  }
}
int analogRead(uint8_t) {
  const char *adc = getenv("SKINPS_ADC");
  return adc ? atoi(adc) : 512;
}
unsigned long micros() { return (unsigned long)(nowUs() - START); }
unsigned long millis() { return (unsigned long)((nowUs() - START) / 1000); }
void delayMicroseconds(unsigned int us) {
  if (CLOCK_STEP) virtualUs += us;
  else usleep(us);
}

void HostSerial::begin(long) {}
int HostSerial::available() {
  if (pending >= 0) return 1;
  struct pollfd p = {0, POLLIN, 0};
  if (poll(&p, 1, 1) <= 0) return 0;
  if (p.revents & (POLLHUP | POLLERR)) exit(0);
  unsigned char c;
  ssize_t n = ::read(0, &c, 1);
  if (n <= 0) exit(0);
  pending = c;
  return 1;
}
int HostSerial::read() {
  if (!available()) return -1;
  int c = pending;
  pending = -1;
  return c;
}
size_t HostSerial::write(const uint8_t *data, size_t n) {
  size_t done = 0;
  while (done < n) {
    ssize_t k = ::write(1, data + done, n - done);
    if (k < 0 && errno != EINTR) exit(1);
    if (k > 0) done += (size_t)k;
  }
  return n;
}

void setup();
void loop();
int main() {
  setup();
  for (;;) loop();
}
