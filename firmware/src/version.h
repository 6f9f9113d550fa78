// version.h: firmware identity reported by HELLO (PROTOCOL.md section 6).
#pragma once

#define PAINTSCAN_FW_VERSION "0.1.0"
#define PAINTSCAN_PROTO_VERSION 1
#define PAINTSCAN_BOARD "MEGA2560"
#define PAINTSCAN_CAPS "XY,POL,LED,PROJ,CAM3,DIST2,SEQ24,HB,CRC"
#ifndef PAINTSCAN_BUILD_ID
#define PAINTSCAN_BUILD_ID "nogit"
#endif
