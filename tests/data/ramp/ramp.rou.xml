<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <vType id="car" vClass="passenger" sigma="0" maxSpeed="30"/>
    <route id="exit" edges="main0 accel curve main2 offramp"/>
    <route id="through" edges="main0 accel curve main2 main3"/>
    <route id="merge" edges="onramp accel curve main2 main3"/>
    <route id="late_exit" edges="main2 offramp"/>
    <flow id="bg" type="car" route="through" begin="0" end="60" vehsPerHour="600" departLane="random" departSpeed="max"/>
    <flow id="bgm" type="car" route="merge" begin="0" end="60" vehsPerHour="200" departSpeed="max"/>
    <!-- two strategic changes to the off-ramp with room to spare -->
    <vehicle id="ego_exit" type="car" route="exit" depart="1" departLane="2" departSpeed="max">
        <param key="nlk.profile" value="balanced"/>
    </vehicle>
    <!-- keep-right and speed-gain changes, through the diverge -->
    <vehicle id="ego_through" type="car" route="through" depart="3" departLane="1" departSpeed="max">
        <param key="nlk.profile" value="cautious"/>
    </vehicle>
    <!-- on-ramp: must leave the acceleration lane before it ends -->
    <vehicle id="ego_merge" type="car" route="merge" depart="6" departSpeed="max">
        <param key="nlk.profile" value="aggressive"/>
    </vehicle>
    <!-- two changes in 320 m: shortened (urgent) lane changes -->
    <vehicle id="ego_late" type="car" route="late_exit" depart="20" departLane="2" departPos="280" departSpeed="max">
        <param key="nlk.profile" value="balanced"/>
    </vehicle>
</routes>
