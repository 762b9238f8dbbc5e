<?xml version="1.0" encoding="UTF-8"?>
<!--
  Default Cyclone DDS configuration of vsa_cubebot_control's `dds` transport, used when
  CYCLONEDDS_URI is unset: everything stays on the loopback interface of this machine.
  Loopback has no multicast on Linux, so discovery is unicast to 127.0.0.1: every participant
  takes a free participant index (port) and probes the ports of indices 0..MaxAutoParticipantIndex.
  Different ROS_DOMAIN_IDs use disjoint port ranges, so they do not see each other.
  To reach other machines, point CYCLONEDDS_URI at your own configuration (or set it to an
  empty string for Cyclone's built-in defaults).
-->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface address="127.0.0.1"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <DontRoute>true</DontRoute>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
    <!-- fast repair of a lost sample for reliable readers (a ros2_control controller reading the servo's
         commands): heartbeats every 10 ms (Cyclone: 100 ms), NACKs answered after 2 ms, as in the
         multi-host configs. One datagram lost on loopback otherwise held a reliable 1 kHz stream
         back ~100 ms (doc/servo_nodes.md, session 7). -->
    <Internal>
      <HeartbeatInterval min="2 ms" minsched="5 ms" max="100 ms">10 ms</HeartbeatInterval>
      <NackDelay>2 ms</NackDelay>
    </Internal>
  </Domain>
</CycloneDDS>
