// A PX4-side peer built against eProsima Fast DDS, the DDS of the Micro XRCE-DDS Agent
// (tests/test_dds_fastdds_interop.py builds and runs it; the types come from px4.idl, which
// the test writes from the px4_msgs digest, through fastddsgen).
//
//   fastdds_peer DOMAIN SECONDS
//
// Publishes VehicleAttitude on rt/fmu/out/vehicle_attitude at 100 Hz (best effort,
// transient local, keep last: PX4's writer QoS) with timestamp_sample = k * 10000 us and
// q = (cos(k/200), sin(k/200), 0, 0), and VehicleStatus (release 1.16: rt/fmu/out/vehicle_status_v1)
// armed in OFFBOARD at 10 Hz; reads ActuatorMotors on rt/fmu/in/actuator_motors
// (best effort, volatile: PX4's reader QoS) and prints one line per sample:
//   motors TIMESTAMP_SAMPLE REVERSIBLE_FLAGS C0 .. C11
// then "attitude_sent N" and exits. Loopback only (UDPv4 on 127.0.0.1, initial peer 127.0.0.1).
#include "px4PubSubTypes.h"

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <thread>

using namespace eprosima::fastdds::dds;
using px4_msgs::msg::dds_::ActuatorMotors_;
using px4_msgs::msg::dds_::ActuatorMotors_PubSubType;
using px4_msgs::msg::dds_::VehicleAttitude_;
using px4_msgs::msg::dds_::VehicleAttitude_PubSubType;
using px4_msgs::msg::dds_::VehicleStatus_;
using px4_msgs::msg::dds_::VehicleStatus_PubSubType;

int main(int argc, char** argv)
{
    if (argc != 3) {
        std::fprintf(stderr, "usage: fastdds_peer DOMAIN SECONDS\n");
        return 2;
    }
    const int domain = std::atoi(argv[1]);
    const double seconds = std::atof(argv[2]);

    DomainParticipantQos pqos;
    pqos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList.push_back("127.0.0.1");
    pqos.transport().user_transports.push_back(udp);
    eprosima::fastrtps::rtps::Locator_t peer;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, 127, 0, 0, 1);
    pqos.wire_protocol().builtin.initialPeersList.push_back(peer);
    DomainParticipant* dp = DomainParticipantFactory::get_instance()->create_participant(domain, pqos);
    if (dp == nullptr) {
        std::fprintf(stderr, "no participant\n");
        return 1;
    }
    TypeSupport attitude_type(new VehicleAttitude_PubSubType());
    TypeSupport motors_type(new ActuatorMotors_PubSubType());
    TypeSupport status_type(new VehicleStatus_PubSubType());
    attitude_type.register_type(dp);
    motors_type.register_type(dp);
    status_type.register_type(dp);
    Topic* status_topic = dp->create_topic("rt/fmu/out/vehicle_status_v1", status_type.get_type_name(), TOPIC_QOS_DEFAULT);
    Topic* attitude_topic = dp->create_topic("rt/fmu/out/vehicle_attitude", attitude_type.get_type_name(), TOPIC_QOS_DEFAULT);
    Topic* motors_topic = dp->create_topic("rt/fmu/in/actuator_motors", motors_type.get_type_name(), TOPIC_QOS_DEFAULT);

    DataWriterQos wq = DATAWRITER_QOS_DEFAULT;
    wq.reliability().kind = BEST_EFFORT_RELIABILITY_QOS;
    wq.durability().kind = TRANSIENT_LOCAL_DURABILITY_QOS;
    wq.history().kind = KEEP_LAST_HISTORY_QOS;
    wq.history().depth = 1;
    DataReaderQos rq = DATAREADER_QOS_DEFAULT;
    rq.reliability().kind = BEST_EFFORT_RELIABILITY_QOS;
    rq.durability().kind = VOLATILE_DURABILITY_QOS;
    rq.history().kind = KEEP_LAST_HISTORY_QOS;
    rq.history().depth = 32;
    Publisher* publisher = dp->create_publisher(PUBLISHER_QOS_DEFAULT);
    DataWriter* writer = publisher->create_datawriter(attitude_topic, wq);
    DataWriter* status_writer = publisher->create_datawriter(status_topic, wq);
    DataReader* reader = dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT)->create_datareader(motors_topic, rq);

    const auto start = std::chrono::steady_clock::now();
    long sent = 0;
    for (long k = 0;; ++k) {
        const auto due = start + std::chrono::milliseconds(10 * k);
        if (std::chrono::duration<double>(due - start).count() > seconds) {
            break;
        }
        std::this_thread::sleep_until(due);
        VehicleAttitude_ att;
        att.timestamp(k * 10000);
        att.timestamp_sample(k * 10000);
        att.q({static_cast<float>(std::cos(k / 200.0)), static_cast<float>(std::sin(k / 200.0)), 0.f, 0.f});
        att.delta_q_reset({0.f, 0.f, 0.f, 0.f});
        att.quat_reset_counter(0);
        writer->write(&att);
        ++sent;
        if (k % 10 == 0) {
            VehicleStatus_ status;  // every other field zero
            status.timestamp(k * 10000);
            status.arming_state(2);  // ARMED
            status.nav_state(14);  // OFFBOARD
            status_writer->write(&status);
        }
        ActuatorMotors_ m;
        SampleInfo info;
        while (reader->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
            if (!info.valid_data) {
                continue;
            }
            std::printf("motors %llu %u", static_cast<unsigned long long>(m.timestamp_sample()),
                        static_cast<unsigned>(m.reversible_flags()));
            for (float c : m.control()) {
                std::printf(" %.9g", c);
            }
            std::printf("\n");
        }
        std::fflush(stdout);
    }
    std::printf("attitude_sent %ld\n", sent);
    std::fflush(stdout);
    DomainParticipantFactory::get_instance()->delete_participant(dp);
    return 0;
}
