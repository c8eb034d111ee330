<?xml version="1.0" encoding="UTF-8" ?>
<!--
  "juggler launch" with transport udp: every node of the graph on Fast DDS over UDPv4 only, no shared
  memory: what the nodes use between computers (docs/hardware.md, "Running the nodes on several
  computers"). Discovery follows ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_STATIC_PEERS (rmw_fastrtps
  adds the peers; LOCALHOST turns multicast off).

  A 640x480 mono8 image is 307 KB of CDR: Fast DDS cuts it into RTPS fragments of at most
  maxMessageSize (65500 B, so 5 datagrams), and IP cuts each datagram into MTU-sized packets
  (44 on a 1500 B link). Losing one packet loses the image (best effort). The receive buffer must
  hold a burst of several images: the kernel default (net.core.rmem_default, 208 KiB) holds
  less than one, and the vision node lost most images with it. 4 MiB buffers (13 images) need
  net.core.rmem_max and net.core.wmem_max >= 4194304 (sysctl; Linux caps SO_RCVBUF there).

  Discovery: no multicast (the empty unicast locator keeps Fast DDS from adding its default
  multicast one); the initial peers are this host (127.0.0.1) and ROS_STATIC_PEERS, which
  rmw_fastrtps appends. The nodes run with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: with LOCALHOST,
  rmw_fastrtps (Jazzy) replaces the profile's transports by its own SHM + UDPv4 (measured).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>juggler_udp</transport_id>
      <type>UDPv4</type>
      <maxMessageSize>65500</maxMessageSize>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="juggler_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>juggler_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <sendSocketBufferSize>4194304</sendSocketBufferSize>
      <listenSocketBufferSize>4194304</listenSocketBufferSize>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator/>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
